"""``python -m spt_dgpq.cli``."""

from spt_dgpq.cli import main

main()
