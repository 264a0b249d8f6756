"""The command-line programs: ``rpe-train`` (``train``), ``rpe-sweep`` (``sweep``),
``rpe-eval`` (``eval``) and ``rpe-report`` (``report``). ``python -m rpe_core.cli.train``
runs rpe-train."""
