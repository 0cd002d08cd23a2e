#!/bin/bash
# Usage: make_ur5_source.sh WHEEL OUT_DIR  (WHEEL: example_robot_data-6.0.0-0-py3-none-any.whl)
set -euo pipefail
wheel=$1; out=$2
tmp=$(mktemp -d); unzip -q "$wheel" -d "$tmp"
ur=$tmp/cmeel.prefix/share/example-robot-data/robots/ur_description
mkdir -p "$out/meshes"
cp "$ur"/meshes/ur5/collision/*.stl "$out/meshes/"
# visual meshes -> the collision STLs (6.4 MB of COLLADA not shipped); mesh paths relative
sed -e 's#package://example-robot-data/robots/ur_description/meshes/ur5/visual/\([a-z0-9]*\)\.dae#meshes/\1.stl#' \
    -e 's#package://example-robot-data/robots/ur_description/meshes/ur5/collision/#meshes/#' \
    "$ur/urdf/ur5_joint_limited_robot.urdf" > "$out/ur5.urdf"
# mounted on a 5 cm plate: on the floor the upper arm is never more than 3.0 cm from it
python3 - "$out/ur5.urdf" <<'PY'
import sys
p = sys.argv[1]
s = open(p).read()
old = '<child link="base_link"/>\n    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.0"/>'
assert s.count(old) == 1
open(p, "w").write(s.replace(old, old.replace('xyz="0.0 0.0 0.0"', 'xyz="0.0 0.0 0.05"')))
PY
cp "$ur/srdf/ur5_joint_limited_robot.srdf" "$out/ur5.srdf"
rm -rf "$tmp"
