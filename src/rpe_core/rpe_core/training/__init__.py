"""Training in one place: the in-process loop (``loop``), the rpe-train CLI (``cli``),
offline training from a bag (``offline``), and their parts: the component factory
(``factory``), the RNG and determinism helpers (``rng``) and the stats window (``stats``).

``rpe_core.trainer`` re-exports the public names for the callers that import it."""
