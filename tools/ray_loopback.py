"""Check the loopback cluster recipe of docs/guides/cluster.md on this machine, with ``ss``.

Starts the guardian as the guide says (``python -m alice_il.experiments.ray_head CPUS``, in a
session of its own, reading a pipe), joins it as ``bench --address 127.0.0.1:PORT`` does and runs
one task, so that the GCS, the raylet, its agents, a worker and this driver all have their
sockets open. Then it lists every TCP and UDP socket of those processes with ``ss -tuanp`` and
requires each local and peer address to be loopback (127.0.0.0/8 or ::1; a listener's peer is
``*``). Then it stops the cluster by the process it started — it closes the guardian's stdin —
and requires every process of the cluster to be gone. Prints the sockets; exits 1 on any failure.

    python tools/ray_loopback.py [--cpus 1]
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SS = re.compile(r"^(?P<net>\S+)\s+(?P<state>\S+)\s+\d+\s+\d+\s+(?P<local>\S+)\s+(?P<peer>\S+)\s*(?P<users>.*)$")


def descendants(pid: int) -> set[int]:
    """``pid`` and every process below it (from /proc)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        out.add(p)
        todo += children.get(p, [])
    return out


def loopback(endpoint: str) -> bool:
    host = endpoint.rsplit(":", 1)[0].strip("[]").split("%")[0]
    if host == "*":
        return True
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        return False
    mapped = getattr(addr, "ipv4_mapped", None)
    return (mapped or addr).is_loopback


def sockets(pids: set[int]) -> list[tuple[str, bool]]:
    """Every socket ``ss -tuanp`` shows for ``pids``: (its line, whether it is loopback-only)."""
    out = []
    for line in subprocess.run(["ss", "-tuanp"], capture_output=True, text=True, check=True).stdout.splitlines()[1:]:
        m = SS.match(line)
        if m is None or not {int(p) for p in re.findall(r"pid=(\d+)", m["users"])} & pids:
            continue
        peer_ok = m["peer"] in ("*:*", "0.0.0.0:*", "[::]:*") and m["state"] in ("LISTEN", "UNCONN")
        out.append((" ".join(line.split()), loopback(m["local"]) and (peer_ok or loopback(m["peer"]))))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cpus", type=int, default=1)
    a = ap.parse_args()
    from alice_il.experiments import ray_backend

    with tempfile.TemporaryFile() as log:
        t0 = time.perf_counter()
        head = subprocess.Popen([sys.executable, "-m", "alice_il.experiments.ray_head", str(a.cpus)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, start_new_session=True,
                                bufsize=0)
        address = ray_backend._await_ready(head, log)
        print(f"guardian pid {head.pid}: READY {address} after {time.perf_counter() - t0:.1f} s")
        import ray

        ray_backend._join(address, dict(ray_backend.THREAD_VARS))
        ray.get(ray.remote(lambda: 0).remote())  # a worker is up too
        tree = descendants(head.pid)
        found = sockets(tree | {os.getpid()})
        ray.shutdown()
        assert head.stdin is not None
        head.stdin.close()  # the stop: the guardian kills every process below it, and nothing else
        head.wait(60)
    time.sleep(1)
    left = sorted(p for p in tree if Path(f"/proc/{p}").exists())
    for line, ok in found:
        print(("ok   " if ok else "BAD  ") + line)
    listening = [line for line, _ in found if " LISTEN " in f" {line} "]
    bad = [line for line, ok in found if not ok]
    print(f"{len(tree)} processes, {len(listening)} listening sockets, {len(bad)} not on loopback; "
          f"left after the stop: {left or 'none'}")
    return 0 if found and listening and not bad and not left else 1


if __name__ == "__main__":
    raise SystemExit(main())
