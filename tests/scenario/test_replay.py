"""The reference UVMS replays bit for bit what main flies since its kernels multiply small matrices in loops.

Each file holds, as exact hexadecimal floats, the first 2 s of three shipped runs (the last xi,
zeta and end-effector position, and tau at the first, middle and last period):
- replay_b93bd60.json: computed by commit b93bd60, the last with the joint count fixed at 6.
  Every size now comes from the model; that arithmetic stayed to the bit until the period moved
  into one compiled call (``uvms.closed_loop``), whose J_e0 and SMC terms come from the compiled
  per-body sums and products instead of pinocchio and matrices: the same equations in another
  order of operations.
- replay_compiled_period.json: computed by that change.
- replay_composite_inertia.json: computed since the plant's M and bias are summed in F_b with
  composite inertias and J_i0_dot is applied without being formed (``uvms.dynamics.bodies.bias_into``),
  and the SMC's C products take no 6x6 matrix: again the same equations in another order.
- replay_loop_linalg.json: computed since the kernels' small products and the weighted inverse's
  solve are loops (``uvms.linalg``) instead of BLAS and LAPACK calls, which sum in their own
  order. From here on, not a bit may change where the algorithm is unchanged.
The earlier recordings stay within ``ROUNDING`` (measured: 2.7e-14 of the largest value from
b93bd60's, 5.0e-14 from the compiled period's and from the composite inertias', each tau of
thesis-4.3-total).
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
RECORDED = json.loads((HERE / "replay_loop_linalg.json").read_text())
BEFORE = {
    name: json.loads((HERE / f"replay_{name}.json").read_text())
    for name in ("b93bd60", "compiled_period", "composite_inertia")
}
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
        for commit, recording in BEFORE.items():
            before = np.array([float.fromhex(v) for v in recording[name][key]])
            error = np.abs(np.ravel(now[key]) - before).max() / np.abs(before).max()
            assert error <= ROUNDING, f"{name}: {key} moved {error:.1e} from {commit}'s"
