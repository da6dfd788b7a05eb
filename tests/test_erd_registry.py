"""Any arm, first try: every fixed-base arm and arm sub-chain of example-robot-data, with the default hybrid.

The list is derived from the package (tests/erd_cases.py), not typed by hand. Each case: load it (gripper and
finger joints locked), perturb it with the default spread (±20 % link masses, ±5 mm CoM, seeded), and run CTC
and the default ``hybrid`` for 1 s at 1 kHz on the generic reference. Asserted: neither diverges, the hybrid
commands no torque beyond the effort limits (where the reference is feasible at all), and its worst-joint L2 is
at most CTC's. A description that fails load-time validation must fail with a clear hybridctl error naming
the link or joint; two variants of one arm (same inertias, placements and limits) run once.
"""

from __future__ import annotations

import pytest
from erd_cases import erd_cases, fingerprint, prepare, run_case

import hybridctl as hc

CASES = erd_cases()
_SEEN: dict = {}


def test_cases_are_derived_from_the_package():
    """The derivation finds the arms issue 10 names and arm sub-chains of multi-arm and floating-base robots."""
    labels = {c.label for c in CASES}
    robots = {c.robot for c in CASES}
    assert {"ur10", "xarm7", "talos_arm", "kinova", "double_pendulum", "panda", "finger_edu"} <= labels
    assert {"baxter", "tiago", "talos", "anymal_kinova", "b1_z1"} <= robots  # sub-chains, the rest locked
    assert all(c.chain is None or len(c.chain) >= 4 for c in CASES)
    assert not any(c.robot in ("anymal", "solo12", "go1") for c in CASES)  # legs only: no arm


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c.label for c in CASES])
def test_default_hybrid_on_every_erd_arm(case):
    """Loads (or is refused clearly), does not diverge, stays within the effort limits, hybrid L2 ≤ CTC's."""
    try:
        exp = prepare(case, T=1.0)
    except hc.HybridCtlError as exc:  # refused at load: the message names what is wrong
        assert isinstance(exc, hc.URDFError), exc
        assert any(w in str(exc) for w in ("link '", "joint '", "joints [")), exc  # names the culprit
        pytest.skip(f"refused at load: {type(exc).__name__}")
    first = _SEEN.setdefault(fingerprint(exp), case.label)
    if first != case.label:
        pytest.skip(f"the same arm as {first}")
    row = run_case(case, exp=exp)
    assert not row["diverged"], row
    if row["feasible"]:
        assert not row["over_hybrid"] and row["clamped_hybrid"] == 0, row
    else:  # the reference needs more than the URDF's effort limits: no controller stays inside them
        assert row["clamped_hybrid"] <= row["clamped_ctc"], row
    assert row["hybrid"] <= row["ctc"], (case.label, row["hybrid"], row["ctc"])
    assert row["chat_ratio"] <= 3.0, (case.label, row["chat_ratio"])
