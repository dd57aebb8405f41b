"""A certificate as a table (Markdown, CSV, JSON) and a figure, and the plan as a table.

:func:`write_certificate` writes ``certificate.md``, ``certificate.csv``,
``certificate.json``, ``starts.csv`` (one row per start) and ``certificate.png|svg``
(certified probability against the slack, with the point estimate): the first six of
:data:`~spt_dgpq.pipeline.rundir.CERTIFICATE_FILES`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq.studies.certify.bounds import CertificatePlan
from spt_dgpq.studies.certify.certificate import Certificate

__all__ = [
    "certificate_csv",
    "certificate_markdown",
    "plan_markdown",
    "plot_certificate",
    "starts_csv",
    "write_certificate",
]

_CSV_COLUMNS = ("event", "slack", "count", "n", "estimate", "bound", "bound_kind", "delta")
_START_COLUMNS = ("start", "x0", "status", "optimal", "outcome", "reach_time")


def _pct(v: float | None, nd: int = 2) -> str:
    return "-" if v is None else f"{100.0 * v:.{nd}f} %"


def certificate_markdown(cert: Certificate, title: str = "") -> str:
    """The certificate as a Markdown table with its counts and settings."""
    c = cert.config
    conf = 100.0 * (1.0 - c.delta)
    lines = [f"## Certificate{': ' + title if title else ''}", ""]
    lines.append(
        f"{cert.n_starts} starts drawn i.i.d. from the task's initial distribution (seed "
        f"{c.seed}); {cert.n_infeasible} proved infeasible (excluded), {cert.n_unproved} "
        f"unproved by the oracle (never certified relative to t*), {cert.n_feasible} in "
        f"the success rows. Confidence {conf:g} %"
        + (
            f" for all rows together (each at delta {c.row_delta:.4g})."
            if c.simultaneous
            else " for each row on its own."
        )
    )
    lines += [
        "",
        "| reached safely within | certified | estimate | lower bound |",
        "|---|---|---|---|",
    ]
    for r in cert.rows:
        lines.append(
            f"| {r['label']} | {r['certified']} / {r['n']} | {_pct(r['estimate'])} | "
            f"**{_pct(r['lower'])}** |"
        )
    col = cert.collision
    lines += [
        "",
        f"Collision: {col['count']} of {col['n']} starts ({_pct(col['estimate'])}); upper "
        f"bound **{_pct(col['upper'], 3)}**.",
    ]
    if cert.reached_infeasible:
        lines.append(
            f"Warning: the controller reached {cert.reached_infeasible} start(s) the oracle "
            "proved infeasible; please report this as a bug."
        )
    return "\n".join(lines) + "\n"


def certificate_csv(cert: Certificate) -> str:
    """One row per slack and one for collisions (``bound`` is lower resp. upper)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_CSV_COLUMNS)
    for r in cert.rows:
        w.writerow(
            [
                "reached_safely",
                r["slack"],
                r["certified"],
                r["n"],
                r["estimate"],
                r["lower"],
                "lower",
                r["delta"],
            ]
        )
    col = cert.collision
    w.writerow(
        [
            "collision",
            "",
            col["count"],
            col["n"],
            col["estimate"],
            col["upper"],
            "upper",
            col["delta"],
        ]
    )
    return buf.getvalue()


def starts_csv(per_start: Sequence[Mapping[str, Any]]) -> str:
    """One row per start: its oracle status and optimum, the controller's outcome and time."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_START_COLUMNS)
    for p in per_start:
        w.writerow(["" if p[k] is None else p[k] for k in _START_COLUMNS])
    return buf.getvalue()


def plot_certificate(cert: Certificate, stem: Path, title: str = "") -> list[Path]:
    """Certified probability (lower bound) and point estimate against the slack."""
    from matplotlib.figure import Figure

    from spt_dgpq.analysis.plots import save_figure

    rows = [r for r in cert.rows if r["lower"] is not None]
    fig = Figure(figsize=(1.0 + 0.75 * max(len(rows), 3), 3.6), layout="constrained")
    ax = fig.add_subplot()
    xs = range(len(rows))
    ax.plot(xs, [r["estimate"] for r in rows], "o", color="0.45", label="estimate")
    ax.plot(
        xs,
        [r["lower"] for r in rows],
        "s-",
        color="C0",
        label=f"lower bound ({100 * (1 - cert.config.delta):g} % confidence)",
    )
    ax.set_xticks(list(xs), [r["label"] for r in rows], rotation=30, ha="right")
    ax.set_ylim(min([0.9] + [r["lower"] for r in rows]) - 0.02, 1.005)
    ax.set_ylabel("P(reached safely within slack)")
    ax.set_title(title or "certificate", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return save_figure(fig, stem)


def write_certificate(
    cert: Certificate, out: Path, title: str = "", extra: Mapping[str, Any] | None = None
) -> list[Path]:
    """Write the certificate's files into ``out``, atomically; returns their paths."""
    files = [
        atomic_write_text(out / "certificate.md", certificate_markdown(cert, title)),
        atomic_write_text(out / "certificate.csv", certificate_csv(cert)),
        atomic_write_json(out / "certificate.json", {**cert.summary(), **(extra or {})}),
        atomic_write_text(out / "starts.csv", starts_csv(cert.per_start)),
    ]
    return files + plot_certificate(cert, out / "certificate", title)


def plan_markdown(plans: Sequence[CertificatePlan]) -> str:
    """The plans as a Markdown table (one row per required power)."""
    if not plans:
        return ""
    p0 = plans[0]
    lines = [
        f"Starts needed for a lower bound >= {p0.target:g} at confidence "
        f"{100 * (1 - p0.delta):g} % if the true rate is {p0.rate:g} "
        f"(with no failure allowed: {p0.zero_failure_n}):",
        "",
        "| power | starts N | failures allowed | probability of certifying |",
        "|---|---|---|---|",
    ]
    for p in plans:
        lines.append(f"| {p.required_power:g} | {p.n} | {p.failures_allowed} | {p.power:.3f} |")
    return "\n".join(lines) + "\n"
