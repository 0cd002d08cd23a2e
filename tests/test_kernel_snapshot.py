"""The compiled kernels compute, bit for bit, what they computed before their shared helpers.

The fused state roll-out is on the path of every shipped sCBF row: its edges (states, controls,
times, h, |u − u_nom|, flags), checks and control steps, the point-cloud roll-out's, one
compiled cloud step, the neighbour index's answers, the batch state checks and the QP (Python
and numba) on fixed inputs, against the digests tests/kernel_snapshot.py recorded from the code
before (tests/data/kernel_snapshot.json). The digests hold for the numpy and numba versions they
were made with (the test is skipped under others: a library's own round-off is not a change of
ours).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from kernel_snapshot import REFERENCE

from cbfinc.compiled import fused_rollout

pytestmark = pytest.mark.skipif(not fused_rollout.USE_NUMBA, reason="numba kernels disabled")


def test_kernel_outputs_are_bit_identical_to_the_reference() -> None:
    # In a fresh process, as the reference was recorded: coal's and the kernels' round-off
    # depends on what the process computed before (2.7e-11 m on the batch distances after
    # another world of the same robot was built; so it was before the shared helpers too).
    ref = json.loads(REFERENCE.read_text())
    code = ("import json, sys; sys.path.insert(0, " + repr(str(Path(__file__).parent)) + "); "
            "from kernel_snapshot import digest, snapshot, versions; print(json.dumps("
            "{'versions': versions(), 'arrays': {k: digest(v) for k, v in snapshot().items()}}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    got = json.loads(done.stdout.strip().splitlines()[-1])
    if ref["versions"] != got["versions"]:
        pytest.skip(f"reference made with {ref['versions']}, running {got['versions']}")
    assert sorted(got["arrays"]) == sorted(ref["arrays"])
    differ = [k for k in sorted(got["arrays"]) if got["arrays"][k] != ref["arrays"][k]]
    assert not differ, f"{len(differ)} of {len(got['arrays'])} arrays differ: {differ[:20]}"
