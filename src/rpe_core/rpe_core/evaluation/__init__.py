"""Evaluating a trained run: loading its policy from a run directory or checkpoint, and
its TorchScript export (policy), episodes (episodes), rendering and mp4 (rendering)."""
from .episodes import evaluate_run, run_episodes
from .policy import EvalError, LoadedPolicy, export_run, load_policy
from .rendering import (RENDER_BACKEND, RENDER_SIZE, Mp4Recorder, RendererMissing,
                        make_eval_env, select_render_backend)

__all__ = ['EvalError', 'LoadedPolicy', 'Mp4Recorder', 'RENDER_BACKEND', 'RENDER_SIZE',
           'RendererMissing', 'evaluate_run', 'export_run', 'load_policy', 'make_eval_env',
           'run_episodes', 'select_render_backend']
