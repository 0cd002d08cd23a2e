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

import pytest

from cbfinc.compiled import fused_rollout

pytestmark = pytest.mark.skipif(not fused_rollout.USE_NUMBA, reason="numba kernels disabled")


def test_kernel_outputs_are_bit_identical_to_the_reference() -> None:
    from kernel_snapshot import REFERENCE, digest, snapshot, versions

    ref = json.loads(REFERENCE.read_text())
    if ref["versions"] != versions():
        pytest.skip(f"reference made with {ref['versions']}, running {versions()}")
    got = {k: digest(v) for k, v in snapshot().items()}
    assert sorted(got) == sorted(ref["arrays"])
    differ = [k for k in sorted(got) if got[k] != ref["arrays"][k]]
    assert not differ, f"{len(differ)} of {len(got)} arrays differ: {differ[:20]}"
