"""The allocator setting the command line and the nodes apply at start."""

import platform

import numpy as np

from icgrasp_ros.allocator import keep_freed_memory


def test_keep_freed_memory_takes_effect_on_glibc_and_allocations_still_work():
    assert keep_freed_memory() is (platform.libc_ver()[0] == "glibc")
    big = np.ones((4096, 1024))  # 32 MiB, from the heap now
    assert big.sum() == 4096 * 1024
