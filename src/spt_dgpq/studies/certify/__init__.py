"""Statistical certificates of a deployed controller (``spt-dgpq certify``).

:mod:`~spt_dgpq.studies.certify.bounds` (exact one-sided Clopper-Pearson bounds and the sample
size a certificate needs), :mod:`~spt_dgpq.studies.certify.certificate` (certify any policy on
a task: i.i.d. starts, the exact oracle, rollouts), :mod:`~spt_dgpq.studies.certify.report`
(tables and the figure) and :mod:`~spt_dgpq.studies.certify.runner` (certify a run directory).
"""

from spt_dgpq.studies.certify.bounds import (
    CertificatePlan,
    cp_lower,
    cp_upper,
    plan_certificate,
    zero_failure_n,
)
from spt_dgpq.studies.certify.certificate import (
    DEFAULT_SLACKS,
    Certificate,
    CertifyConfig,
    certificate_starts,
    certify_policy,
    compute_certificate,
)
from spt_dgpq.studies.certify.runner import CertifyReport, certify_run, load_run_policy

__all__ = [
    "DEFAULT_SLACKS",
    "Certificate",
    "CertificatePlan",
    "CertifyConfig",
    "CertifyReport",
    "certificate_starts",
    "certify_policy",
    "certify_run",
    "compute_certificate",
    "cp_lower",
    "cp_upper",
    "load_run_policy",
    "plan_certificate",
    "zero_failure_n",
]
