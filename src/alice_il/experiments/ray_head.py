"""The guardian of a local Ray: ``python -m alice_il.experiments.ray_head NUM_CPUS``.

``ray_backend.local_cluster`` starts it in a session of its own with a pipe as its stdin. It
starts a one-node Ray on loopback, prints ``READY <gcs address>`` and reads the pipe; when the
pipe closes (the driver is done, or died, even by SIGKILL) it stops Ray and kills every process
left below it. It is a child subreaper (Linux), so a Ray process whose parent died (the agents
and workers of a raylet) is re-parented to it rather than to init and is killed too.

Loopback only: Ray replaces a loopback node address with this machine's outward address unless
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (read when ``ray`` is imported; every Ray process started
here inherits it), and only a node address of exactly ``127.0.0.1`` makes the GCS listen on
loopback; every other Ray process listens on the node address. The dashboard head is not
started: even without a dashboard it loads Ray's usage-statistics module, which queries cloud
metadata servers (169.254.169.254 and a DNS name).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
from pathlib import Path

LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
READY = "READY"
PR_SET_CHILD_SUBREAPER = 36


def _become_subreaper() -> None:
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)


def _children() -> list[int]:
    me, kids = os.getpid(), []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):  # the process exited meanwhile
            continue
        if int(fields[1]) == me:
            kids.append(int(stat.parent.name))
    return kids


def _kill_descendants() -> None:
    """SIGKILL and reap this process's children until none is left (as a subreaper, orphaned
    descendants become its children as their parents die)."""
    while kids := _children():
        for pid in kids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        for pid in kids:
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)


def main(argv: list[str]) -> None:
    _become_subreaper()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # SIGTERM cleans up too
    control, report = os.dup(0), os.fdopen(os.dup(1), "w")  # not inherited by Ray's processes
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.dup2(2, 1)  # Ray's output goes to the log, not into the report pipe
    os.environ.pop("RAY_ADDRESS", None)
    os.environ.update(LOOPBACK_ENV)
    try:
        import ray
        from ray._private import node

        if not hasattr(node.Node, "start_api_server"):
            raise SystemExit(f"ray {ray.__version__} offers no way to leave out its dashboard head, which "
                             "contacts non-loopback addresses; start a cluster yourself and pass --address")
        node.Node.start_api_server = lambda self, **kwargs: None  # type: ignore[method-assign]
        ctx = ray.init(address="local", num_cpus=int(argv[0]), include_dashboard=False,
                       _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)
        address = ctx.address_info["gcs_address"]  # type: ignore[attr-defined]
        print(READY, address, file=report, flush=True)
        while os.read(control, 65536):
            pass
        ray.shutdown()
    finally:
        _kill_descendants()


if __name__ == "__main__":
    main(sys.argv[1:])
