"""rpe_core: the ROS-free learning core of rpe-ros.

Plain Python + numpy + torch. The ROS nodes, the in-process trainer ``rpe-train``,
the benchmarks and the tests all drive this same code.

Importing rpe_core before torch makes OpenMP's idle threads sleep instead of spin
(``OMP_WAIT_POLICY=PASSIVE`` unless the variable is already set). rpe-train runs one torch
thread by default (``training.rng.default_threads``); with more, on a machine whose cores
are also busy with other processes, spinning threads wait on each other at every parallel
region -- a TD3 update on 2 spinning threads measured 5.8 updates/s under load against 144
with passive waiting. It takes effect only if torch's OpenMP runtime is not loaded yet.
"""
import os as _os

_os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

__version__ = '0.1.0'
