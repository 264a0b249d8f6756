"""Training in one place: the in-process loop over S >= 1 seeds (``loop``), one seed's run
(``seed_run``), what the loop asks of a learner (``learner``), several seeds in one process
or several (``multiseed``, ``seeds``), offline training from a bag (``offline``), the run
directory's layout (``run_dir``) and checkpoints (``checkpoint``), and their parts: the
component factory (``factory``), the RNG and determinism helpers (``rng``) and the stats
window (``stats``). The rpe-train command line is ``rpe_core.cli.train``."""
