"""Accuracy of the env's fixed-step RK4 against scipy's solve_ivp (DOP853, rtol 1e-10).

    python benchmarks/integration_accuracy.py

Prints, for the passive car and for a seeded random force held over each 10 ms
period, the largest error in z_s and z_u relative to that signal's peak, and
the relative difference of the RMS body acceleration, on the 15 s paper road.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_plant import N_SUB, H, reference_solution, road_samples

from susp_gym.params import QuarterCarParams
from susp_gym.plant import simulate


def main() -> None:
    n = 1500
    cases = {
        "passive, printed damper": (QuarterCarParams(), np.zeros(n)),
        "passive, odd damper": (QuarterCarParams(damper="odd"), np.zeros(n)),
        "random force +-2 kN, seed 7": (QuarterCarParams(), np.random.default_rng(7).uniform(-2000.0, 2000.0, n)),
    }
    print(f"{'case':<30}{'max err z_s / peak':>20}{'max err z_u / peak':>20}{'RMS acc diff':>15}")
    for name, (p, forces) in cases.items():
        ref_x, ref_acc = reference_solution(p, forces, n)
        x, acc = simulate(p, road_samples(n), forces, N_SUB, H)
        e = [np.max(np.abs(x[:, i] - ref_x[:, i])) / np.max(np.abs(ref_x[:, i])) for i in (0, 2)]
        d = np.sqrt(np.mean(acc**2)) / np.sqrt(np.mean(ref_acc**2)) - 1
        print(f"{name:<30}{e[0]:>20.2e}{e[1]:>20.2e}{d:>15.2e}")


if __name__ == "__main__":
    main()
