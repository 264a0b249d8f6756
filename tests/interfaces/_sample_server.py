"""Test helper (not a test): a SampleBatch server with the replay node's size contract.

BAD_SIZE for batch_size 0 or > 1024; otherwise an OK batch whose content is a function
of the request (so the client can check it) and of a per-server call counter.
"""
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException

from rpe_interfaces.srv import SampleBatch

MAX_BATCH = 1024
OBS, ACT = 4, 2


def answer(request, response, calls: int):
    b = request.batch_size
    if b == 0 or b > MAX_BATCH:
        response.status = SampleBatch.Response.BAD_SIZE
        response.message = f'batch_size {b} not in [1, {MAX_BATCH}]'
        return response
    response.status = SampleBatch.Response.OK
    response.generation = 1000 + calls
    response.count, response.obs_dim, response.act_dim = b, OBS, ACT
    response.indices = np.arange(b, dtype=np.int64) * 3 - 1
    response.weights = np.full(b, 0.5, dtype=np.float32)
    actor = request.actor_batch_size or b
    response.roles = (np.arange(b) < actor).astype(np.uint8)
    response.obs = np.arange(b * OBS, dtype=np.float32) * np.float32(0.25)
    response.action = np.linspace(-1, 1, b * ACT).astype(np.float32)
    response.reward = np.arange(b, dtype=np.float32)
    response.next_obs = np.arange(b * OBS, dtype=np.float32) * np.float32(0.25) + np.float32(1)
    response.terminated = (np.arange(b) % 2).astype(np.uint8)
    response.truncated = np.zeros(b, dtype=np.uint8)
    return response


def main() -> int:
    rclpy.init()
    node = rclpy.create_node('sample_server')
    calls = 0

    def callback(request, response):
        nonlocal calls
        calls += 1
        return answer(request, response, calls)

    node.create_service(SampleBatch, '/replay/sample', callback)
    print('server ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
