"""The reference UVMS replays bit for bit what main flew since the period became one compiled call.

Each file holds, as exact hexadecimal floats, the first 2 s of three shipped runs (the last xi,
zeta and end-effector position, and tau at the first, middle and last period):
- replay_b93bd60.json: computed by commit b93bd60, the last with the joint count fixed at 6.
  Every size now comes from the model; that arithmetic stayed to the bit until the period moved
  into one compiled call (``uvms.closed_loop``), whose J_e0 and SMC terms come from the compiled
  per-body sums and products instead of pinocchio and matrices: the same equations in another
  order of operations. Those runs now stay within ``ROUNDING`` of it (measured: 4.4e-14 of the
  largest value, tau of thesis-4.3-total).
- replay_compiled_period.json: computed by that change; from there on, not a bit may change
  where the algorithm is unchanged.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from uvms.scenario.runner import run_scenario
from uvms.scenario.spec import load_scenario

HERE = Path(__file__).parent
RECORDED = json.loads((HERE / "replay_compiled_period.json").read_text())
BEFORE = json.loads((HERE / "replay_b93bd60.json").read_text())
ROUNDING = 1e-12  # of the largest |value| of a quantity: rounding, not a changed algorithm


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_the_reference_replays_bit_for_bit(name: str) -> None:
    a = run_scenario(replace(load_scenario(name), duration=2.0), plots=False).arrays
    now = {
        "xi": a["xi"][-1],
        "zeta": a["zeta"][-1],
        "tau": a["tau"][[0, 124, 249]],
        "ee_position": a["ee_position"][-1],
    }
    for key, values in RECORDED[name].items():
        expected = np.array([float.fromhex(v) for v in values])
        assert np.array_equal(np.ravel(now[key]), expected), f"{name}: {key}"
        before = np.array([float.fromhex(v) for v in BEFORE[name][key]])
        error = np.abs(np.ravel(now[key]) - before).max() / np.abs(before).max()
        assert error <= ROUNDING, f"{name}: {key} moved {error:.1e} from b93bd60's"
