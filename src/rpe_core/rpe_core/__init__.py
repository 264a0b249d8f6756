"""rpe_core: the ROS-free learning core of rpe-ros.

Plain Python + numpy + torch. The ROS nodes, the in-process trainer ``rpe-train``,
the benchmarks and the tests all drive this same code.

Importing rpe_core before torch makes OpenMP's idle threads sleep instead of spin
(``OMP_WAIT_POLICY=PASSIVE`` unless the variable is already set): rpe-train uses one
torch thread per core, and on a machine whose cores are also busy with other processes,
spinning threads wait on each other at every parallel region -- a batched matmul on 2
threads measured 4x slower than on 1 thread under load, and as fast as 1 thread with
passive waiting. It takes effect only if torch's OpenMP runtime is not loaded yet.
"""
import os as _os

_os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

__version__ = '0.1.0'
