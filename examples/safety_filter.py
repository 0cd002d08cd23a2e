"""A teleoperation-like command kept safe by cbfinc.SafetyFilter among moving boxes."""
import numpy as np

import cbfinc
from cbfinc.geometry import CollisionWorld
from cbfinc.scene import Box, Scene

# a box sliding toward the arm at 5 cm/s, and one standing beside it
scene = Scene([Box(center=[0.45, 0.45, 0.45], half_extents=[0.08, 0.08, 0.08],
                   velocity=[0.0, -0.05, 0.0]),
               Box(center=[0.55, -0.25, 0.2], half_extents=[0.1, 0.1, 0.2])])
sf = cbfinc.SafetyFilter("panda", barrier="state")    # the shipped state barrier
world = CollisionWorld(sf.robot, scene)               # to measure the clearance
q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
joystick = np.array([0.5, 0.3, 0.0, 0.4, 0.0, 0.0, 0.0])  # the operator [rad/s]
dt, closest, corrected = 1 / 30, np.inf, 0
for k in range(150):                                  # 5 s at 30 Hz
    t = k * dt
    u, record = sf.filter(q, joystick, scene, t)      # the safe command and what happened
    corrected += record.active
    q = np.clip(q + dt * u, sf.robot.lower, sf.robot.upper)
    closest = min(closest, world.distance(q, t + dt))
print(f"closest approach {closest * 100:.1f} cm, {corrected} of 150 commands corrected")
