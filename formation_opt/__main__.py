"""``python -m formation_opt`` = the ``formation-opt`` command."""

from formation_opt.cli.main import main

main()
