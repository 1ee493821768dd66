"""Tables and files of an evaluation: Table 3 and Table 2 beside the paper, metrics.json, CSV.

Everything here formats :class:`susp_gym.evaluation.EvaluationResult` objects; the
numbers themselves come from the one evaluation path, :func:`susp_gym.evaluation.evaluate`.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from susp_gym.comfort import comfort_label
from susp_gym.evaluation import EvaluationResult
from susp_gym.metrics import TABLE3_KEYS, dump_json
from susp_gym.paper import PAPER_ROW_FOR_POLICY, TABLE2, TABLE3
from susp_gym.plant import STATE_NAMES

TABLE3_HEADERS: dict[str, str] = {
    "peak_acc": "peak z_s''",
    "rms_acc": "RMS z_s''",
    "peak_rsd": "peak RSD",
    "peak_rtf": "peak RTF",
    "rms_rtf": "RMS RTF",
    "peak_force": "peak |u| N",
    "gap": "gap",
}


def _cell(mean: float, std: float | None, width: int, digits: int = 4) -> str:
    if std is None or not math.isfinite(std):
        return f"{mean:.{digits}f}".rjust(width)
    return f"{mean:.{digits}f}±{std:.{digits}f}".rjust(width)


def _cell_for(key: str, mean: float, std: float | None, width: int) -> str:
    # Forces are in N (hundreds): whole newtons; the gap, a ratio to the oracle: two; the rest: four decimals.
    if key == "gap":
        return ("-" if not math.isfinite(mean) else f"{mean:.2f}").rjust(width)
    return _cell(mean, std, width, 0 if key.endswith("force") else 4)


def table_rows(
    results: Sequence[EvaluationResult], meta: dict[str, Any] | None = None, paper_road: bool = True
) -> list[dict[str, Any]]:
    """One row per policy: ``{"policy": name, **meta, "paper_row": ..., key: mean, key_std: std, ...}``.

    ``meta`` (e.g. ``{"road": "ISO 8608 class C at 20 m/s"}``) is repeated in every row. ``paper_row``
    names the paper's Table 3 row to compare with, and is ``None`` off the paper's road (``paper_road=False``).
    ``env_kwargs`` is the row's own env (policies whose observation needs a preview or another filter
    drive an env with those options added).
    """
    rows = []
    for res in results:
        paper = PAPER_ROW_FOR_POLICY.get(res.name) if paper_road else None
        row = {"policy": res.name, **(meta or {}), "env_kwargs": res.env_kwargs, "paper_row": paper}
        rows.append({**row, **res.summary})
    return rows


def format_table3(
    results: Sequence[EvaluationResult],
    keys: Sequence[str] = (*TABLE3_KEYS, "peak_force"),
    show_paper: bool = True,
) -> str:
    """Our Table 3, mean ± std over episodes, each policy followed by the paper's row where it has one.

    A last column gives the change in RMS body acceleration against ``passive`` when it was evaluated.
    ``show_paper=False`` leaves the paper's rows out (they belong to the paper's road only). When the
    summaries carry a ``gap`` (:func:`susp_gym.fronts.gap`), it is a column too ("-" where undefined).
    """
    if "gap" not in keys and any("gap" in r.summary for r in results):
        keys = (*keys, "gap")
    spread = any(r.summary.get("episodes", 1) > 1 for r in results)
    width = 17 if spread else 11
    passive = next((r.summary["rms_acc"] for r in results if r.name == "passive"), None)
    head = f"{'policy':<20}" + "".join(TABLE3_HEADERS.get(k, k).rjust(width) for k in keys)
    if passive is not None:
        head += "  RMS z_s'' vs passive"
    lines = [head, "-" * len(head)]
    for res in results:
        s = res.summary
        row = f"{res.name:<20}" + "".join(
            _cell_for(k, s.get(k, math.nan), s.get(f"{k}_std") if spread else None, width) for k in keys
        )
        if passive is not None:
            row += f"  {100.0 * (s['rms_acc'] / passive - 1.0):+.1f} %"
        lines.append(row)
        paper = PAPER_ROW_FOR_POLICY.get(res.name) if show_paper else None
        if paper is not None:
            cells = "".join((f"{TABLE3[paper][k]:.4f}" if k in TABLE3[paper] else "-").rjust(width) for k in keys)
            line = f"{'  paper ' + paper:<20}" + cells
            if passive is not None:
                line += f"  {100.0 * (TABLE3[paper]['rms_acc'] / TABLE3['passive']['rms_acc'] - 1.0):+.1f} %"
            lines.append(line)
    failed = [r for r in results if r.summary.get("failure_rate", 0.0) > 0.0]
    if failed:
        lines.append("")
        for r in failed:
            t_end = r.trajectory.time[-1] if len(r.trajectory.time) else 0.0
            how = "diverged" if r.trajectory.extra.get("diverged") else "used up the suspension travel"
            lines.append(
                f"{r.name}: {r.summary['failure_rate']:.0%} of episodes ended early "
                f"(first episode {how} at t = {t_end:.2f} s); its numbers cover only that part"
            )
    return "\n".join(lines)


def format_comfort(results: Sequence[EvaluationResult]) -> str:
    """ISO 2631-1 comfort per policy: Wk-weighted RMS body acceleration, VDV, Annex C band of the mean a_w.

    A last column gives the change in weighted RMS against ``passive`` when it was evaluated.
    """
    spread = any(r.summary.get("episodes", 1) > 1 for r in results)
    width = 15 if spread else 13
    passive = next((r.summary["wk_rms_acc"] for r in results if r.name == "passive"), None)
    head = f"{'policy':<20}" + "Wk RMS m/s²".rjust(width) + "VDV m/s^1.75".rjust(width) + "  ISO 2631-1 band"
    if passive is not None:
        head += " " * 9 + "Wk RMS vs passive"
    lines = [head, "-" * len(head)]
    for res in results:
        s = res.summary
        row = f"{res.name:<20}" + "".join(
            _cell(s[k], s.get(f"{k}_std") if spread else None, width, 3) for k in ("wk_rms_acc", "vdv")
        )
        row += f"  {comfort_label(s['wk_rms_acc']):<24}"
        if passive is not None:
            row += f" {100.0 * (s['wk_rms_acc'] / passive - 1.0):+.1f} %"
        lines.append(row)
    return "\n".join(lines)


def format_table2(result: EvaluationResult, show_paper: bool = True) -> str:
    """Estimation errors (peak and RMS of x - x_hat) of one policy's runs next to Table 2.

    ``show_paper=False`` leaves the paper's rows out (they belong to the paper's road only).
    """
    spread = result.summary.get("episodes", 1) > 1
    width = 22 if spread else 12
    lines = [f"{'estimation error':<24}" + "".join(n.rjust(width) for n in STATE_NAMES)]
    for kind in ("peak", "rms"):
        s = result.summary
        cells = []
        for n in STATE_NAMES:
            key = f"{kind}_err_{n}"
            text = f"{s[key]:.3e}" + (f"±{s[f'{key}_std']:.1e}" if spread else "")
            cells.append(text.rjust(width))
        lines.append(f"{kind + ' (' + result.name + ')':<24}" + "".join(cells))
        if show_paper:
            paper = "".join(f"{TABLE2[kind][n]:.3e}".rjust(width) for n in STATE_NAMES)
            lines.append(f"{kind + ' (paper)':<24}" + paper)
    return "\n".join(lines)


def _csv_cell(value: Any) -> Any:
    """A CSV cell: empty for None, JSON for a dict (a row's env kwargs), the value otherwise."""
    if value is None:
        return ""
    return json.dumps(value, sort_keys=True) if isinstance(value, dict) else value


def write_metrics(
    results: Sequence[EvaluationResult],
    out_dir: Path,
    meta: dict[str, Any] | None = None,
    paper_road: bool = True,
) -> list[Path]:
    """Write ``metrics.json`` (list of :func:`table_rows`) and ``metrics.csv`` (the same rows).

    ``meta`` (e.g. the road) is repeated in every row.

    Returns:
        The paths written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = table_rows(results, meta, paper_road=paper_road)
    json_path = out_dir / "metrics.json"
    json_path.write_text(dump_json(rows))  # no value: null
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    csv_path = out_dir / "metrics.csv"
    with csv_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_cell(row.get(k)) for k in columns})
    return [json_path, csv_path]
