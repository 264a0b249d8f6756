"""Training in one place: the in-process loop over S >= 1 seeds (``loop``), one seed's run
(``seed_run``), what the loop asks of a learner (``learner``), the rpe-train CLI (``cli``),
offline training from a bag (``offline``), and their parts: the component factory
(``factory``), the RNG and determinism helpers (``rng``) and the stats window (``stats``).

``rpe_core.trainer`` re-exports the public names for the callers that import it."""
