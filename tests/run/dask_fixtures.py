"""Helpers for the Dask tests: task functions the workers run, a worker killer, and a socket inspector.

The workers unpickle the functions below; they are sent by value, so the worker processes need not be
able to import this test package.
"""

from __future__ import annotations

import ipaddress
import os
import signal
import sys
import threading
import time

import cloudpickle
import psutil

cloudpickle.register_pickle_by_value(sys.modules[__name__])


def slow_pid(task: int, seconds: float = 0.4) -> tuple[int, int]:
    time.sleep(seconds)
    return task, os.getpid()


def resources_left(task: int) -> dict[str, float]:
    """What the worker has left of its resources while this task runs (the task holds its share)."""
    from distributed import get_worker

    return dict(get_worker().state.available_resources)


def executing_keys(dask_worker) -> list[str]:
    return [str(ts.key) for ts in dask_worker.state.executing]


class WorkerKiller(threading.Thread):
    """kill -9 the first worker process seen running a task whose key contains `key_part`."""

    def __init__(self, client, key_part: str = "", timeout_s: float = 120.0):
        super().__init__(daemon=True)
        self.client, self.key_part, self.timeout_s = client, key_part, timeout_s
        self.killed: tuple[str, int, str] | None = None  # (worker address, pid, key it was running)
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            deadline = time.monotonic() + self.timeout_s
            while time.monotonic() < deadline and self.killed is None:
                running = self.client.run(executing_keys)
                for address, keys in running.items():
                    hit = [k for k in keys if self.key_part in k]
                    if hit:
                        pid = self.client.run(os.getpid, workers=[address])[address]
                        os.kill(pid, signal.SIGKILL)
                        self.killed = (address, pid, hit[0])
                        return
                time.sleep(0.02)
        except BaseException as e:  # surfaced by the test
            self.error = e


def non_loopback_sockets(process: psutil.Process | None = None) -> list[str]:
    """Internet sockets of this process and all its descendants that are not on 127.0.0.1 / ::1."""
    root = process or psutil.Process()
    bad = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            connections = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        for c in connections:
            for end in (c.laddr, c.raddr):
                if end and not ipaddress.ip_address(end.ip).is_loopback:
                    bad.append(f"pid {proc.pid}: {c.laddr} -> {c.raddr} ({c.status})")
    return bad
