"""Rendering an evaluation: MuJoCo's offscreen renderer (``MUJOCO_GL``, default ``egl``)
and an mp4 of the frames (imageio-ffmpeg); where either is missing, ``RendererMissing``
names what is missing."""
from __future__ import annotations

import ctypes.util
import os
from pathlib import Path

import numpy as np

from .policy import EvalError

RENDER_BACKEND = 'egl'      # MUJOCO_GL when unset: headless, no display needed
RENDER_SIZE = 480


class RendererMissing(Exception):
    """No offscreen renderer or mp4 writer here (exit 3)."""


_GL_LIBRARIES = {'egl': ('EGL', 'Debian: apt-get install libegl1 libegl-mesa0'),
                 'osmesa': ('OSMesa', 'Debian: apt-get install libosmesa6')}


def _renderer_hint(backend: str) -> str:
    if backend == 'glfw':
        return 'GLFW needs a display; set MUJOCO_GL=egl to render headless'
    if backend not in _GL_LIBRARIES:
        return f'MUJOCO_GL must be egl, osmesa or glfw, got {backend!r}'
    lib, install = _GL_LIBRARIES[backend]
    if ctypes.util.find_library(lib) is None:
        return f'lib{lib} is not installed ({install})'
    return f'lib{lib} is installed but did not give a rendering context ({install})'


def mp4_writer():
    try:
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:   # not installed, or its ffmpeg binary is missing
        raise RendererMissing(f'--render needs the mp4 writer imageio-ffmpeg '
                              f'(pip install imageio-ffmpeg): {exc}') from None
    return imageio_ffmpeg


class Mp4Recorder:
    """Frames of one episode -> an mp4 file, written to a temporary name then renamed."""

    def __init__(self, path: Path, fps: int):
        self.ffmpeg = mp4_writer()
        self.path, self.fps = Path(path), int(fps)
        self.tmp = self.path.with_name(f'.{self.path.stem}.tmp{self.path.suffix}')
        self.writer = None
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        if self.writer is None:
            h, w = frame.shape[:2]
            self.writer = self.ffmpeg.write_frames(str(self.tmp), (w, h), fps=self.fps,
                                                   macro_block_size=2, quality=7)
            self.writer.send(None)
        self.writer.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            os.replace(self.tmp, self.path)

    def abort(self) -> None:
        if self.writer is not None:
            try:
                self.writer.close()
            except Exception:
                pass
            self.writer = None
        self.tmp.unlink(missing_ok=True)


def select_render_backend() -> str:
    """MUJOCO_GL (default egl) and PyOpenGL's platform; both are read at their first import,
    so this runs before anything imports mujoco."""
    backend = os.environ.setdefault('MUJOCO_GL', RENDER_BACKEND)
    if backend in ('egl', 'osmesa'):
        os.environ.setdefault('PYOPENGL_PLATFORM', backend)
    try:
        import mujoco  # noqa: F401  (loads the GL backend, or fails without it)
    except ImportError as exc:
        if getattr(exc, 'name', None) == 'mujoco':
            raise RendererMissing('--render needs MuJoCo (pip install mujoco)') from None
        raise RendererMissing(_render_failure(backend, exc)) from None
    except Exception as exc:
        raise RendererMissing(_render_failure(backend, exc)) from None
    return backend


def make_eval_env(env_id: str, seed: int, render: bool, width: int, height: int,
                  options: dict | None = None):
    """The evaluation env; with ``render`` an rgb_array env whose first frame rendered.
    ``options``: make_env's env_kwargs, gym_packages and wrappers (envs.env_options)."""
    from ..envs import make_env
    options = options or {}
    if not render:
        return make_env(env_id, seed=seed, **options)
    backend = select_render_backend()
    try:
        env = make_env(env_id, seed=seed, render_mode='rgb_array', width=width, height=height,
                       **options)
    except ValueError as exc:
        raise EvalError(str(exc)) from None
    except TypeError:    # not a MuJoCo env: no width/height keywords
        env = make_env(env_id, seed=seed, render_mode='rgb_array', **options)
    except Exception as exc:
        raise RendererMissing(_render_failure(backend, exc)) from None
    try:
        env.reset(seed=seed)
        frame = env.render()
    except Exception as exc:
        env.close()
        raise RendererMissing(_render_failure(backend, exc)) from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        env.close()
        raise RendererMissing(f'{env_id} rendered no rgb frame ({type(frame).__name__})')
    return env


def _render_failure(backend: str, exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return (f'no offscreen renderer: MuJoCo with MUJOCO_GL={backend} failed '
            f'({type(exc).__name__}: {text}); {_renderer_hint(backend)}')
