"""``compare --certify N``: a certificate of every run of a comparison, and their table.

Every (method, seed) run is certified on the same ``N`` starts (the certificate's own
stream, seed 0: :func:`~spt_dgpq.studies.certify.certificate.certificate_starts`), so the
oracle solves them once; each run's certificate is in ``RUN_DIR/certificate/`` and
``OUT/certificate.md|csv|json`` holds one row per run: the lower bounds per slack and the
upper bound on the collision probability.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq.studies.certify import CertifyConfig, CertifyReport, certify_run
from spt_dgpq.studies.compare.config import CompareConfig, CompareRun

__all__ = ["certificate_row", "certificate_table", "certify_runs"]


def certificate_row(method: str, label: str, seed: int, rep: CertifyReport) -> dict[str, Any]:
    """One row of :func:`certificate_table`: the counts, bounds and estimates of ``rep``."""
    cert = rep.certificate
    return {
        "method": method,
        "label": label,
        "seed": seed,
        "starts": cert.n_starts,
        "infeasible": cert.n_infeasible,
        "unproved": cert.n_unproved,
        **{f"lower[{r['slack']}]": r["lower"] for r in cert.rows},
        **{f"estimate[{r['slack']}]": r["estimate"] for r in cert.rows},
        "collisions": cert.collision["count"],
        "collision_upper": cert.collision["upper"],
    }


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100.0 * v:.2f}"


def certificate_table(rows: Sequence[dict[str, Any]], cfg: CertifyConfig) -> str:
    """The runs' certificates as one Markdown table (lower bounds in %, per slack)."""
    from spt_dgpq.studies.certify.certificate import parse_slack

    labels = [parse_slack(s).label for s in cfg.slacks]
    conf = f"{100 * (1 - cfg.delta):g} %"
    head = "| method | seed | infeasible / unproved | " + " | ".join(labels) + " | collision |"
    lines = [
        f"Lower bounds (%) at {conf} confidence on P(reached safely within the slack of t*) "
        f"and upper bound (%) on P(collision), {cfg.n} i.i.d. starts per run; infeasible "
        "starts are excluded from the success columns, unproved ones never certified "
        "relative to t*.",
        "",
        head,
        "|" + "---|" * (len(labels) + 4),
    ]
    for r in rows:
        cells = [_pct(r[f"lower[{s}]"]) for s in cfg.slacks]
        lines.append(
            f"| {r['label']} | {r['seed']} | {r['infeasible']} / {r['unproved']} | "
            + " | ".join(cells)
            + f" | {_pct(r['collision_upper'])} |"
        )
    return "\n".join(lines) + "\n"


def _csv(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


def certify_runs(
    cfg: CompareConfig,
    out: Path,
    runs: Sequence[CompareRun],
    say: Callable[[str], None],
) -> tuple[list[dict[str, Any]], str, list[Path]]:
    """Certify every run (``cfg.certify`` starts) and write the comparison's table.

    Returns:
        ``(rows, table_md, files)``.
    """
    ccfg = CertifyConfig(n=cfg.certify, jobs=cfg.jobs, max_nodes=cfg.max_nodes)
    rows: list[dict[str, Any]] = []
    done: list[Path] = []
    for run in runs:
        rep = certify_run(run.run_dir, ccfg, oracle_from=done)
        done.append(rep.out_dir)
        rows.append(certificate_row(run.method, rep.label, run.seed, rep))
        say(
            f"certified {run.name}: {rep.certificate.rows[-1]['label']} lower bound "
            f"{_pct(rep.certificate.rows[-1]['lower'])} %"
        )
    table = certificate_table(rows, ccfg)
    files = [
        atomic_write_text(out / "certificate.md", f"# Certificates: {cfg.label}\n\n{table}"),
        atomic_write_text(out / "certificate.csv", _csv(rows)),
        atomic_write_json(out / "certificate.json", {"config": ccfg.to_dict(), "rows": rows}),
    ]
    return rows, table, files
