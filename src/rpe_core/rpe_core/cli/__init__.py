"""The command-line programs: ``rpe-train`` (``train``), ``rpe-sweep`` (``sweep``),
``rpe-eval`` (``eval``) and ``rpe-report`` (``report``), each its argument parser and
``main`` over the library (``training``, ``sweeps``, ``evaluation``, ``reports``).
``python -m rpe_core.cli.train`` runs rpe-train."""
