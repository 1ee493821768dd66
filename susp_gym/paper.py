"""Numbers printed in the seed paper, for side-by-side comparison.

Chen, Han, Luo, Guo, Mechanics & Industry 21, 611 (2020).
"""

from __future__ import annotations

# Table 3: peak and RMS body acceleration (m/s^2), peak RSD, peak and RMS RTF.
TABLE3: dict[str, dict[str, float]] = {
    "passive": {"peak_acc": 0.6036, "rms_acc": 0.2328, "peak_rsd": 0.0643, "peak_rtf": 0.136, "rms_rtf": 0.0490},
    "pismc": {"peak_acc": 0.3357, "rms_acc": 0.1681, "peak_rsd": 0.4753, "peak_rtf": 0.1376, "rms_rtf": 0.0515},
    "lqr": {"peak_acc": 0.7331, "rms_acc": 0.3588, "peak_rsd": 0.1414, "peak_rtf": 0.0750, "rms_rtf": 0.0370},
}

# Table 2: Kalman filter estimation errors (peak and RMS of x - x_hat), SI units.
TABLE2: dict[str, dict[str, float]] = {
    "peak": {"z_s": 0.0050, "z_s_dot": 0.0356, "z_u": 6.823e-4, "z_u_dot": 0.0606},
    "rms": {"z_s": 0.0017, "z_s_dot": 0.0112, "z_u": 2.085e-4, "z_u_dot": 0.0156},
}

# Which shipped policy each paper row is compared with.
PAPER_ROW_FOR_POLICY: dict[str, str] = {
    "passive": "passive",
    "pismc": "pismc",
    "pismc-paper": "pismc",
    "lqr": "lqr",
    "lqr-sdre": "lqr",
}
