"""Reinforcement-learning baselines (sRL, sOpt): the gymnasium environment over our
simulation, DDPG training, and the trained actor as a NumPy controller.

Only :mod:`cbfinc.rl.env` and :mod:`cbfinc.rl.train` import gymnasium / stable-baselines3 (the
``rl`` extra); :mod:`cbfinc.rl.actor` (the checkpoint, the NumPy actor and its controllers)
needs neither, so planning with a shipped actor does not need them.
"""
