"""Suites on Ray: each job (a cell's missing seeds) is one Ray task; rows come back to the driver.

``alice-il bench SUITE --backend ray [--address auto|local|HOST:PORT]``. With an address (or
``$RAY_ADDRESS``) the driver joins that cluster, once the address has the form of one and a
gRPC server answers there (``cluster_address``); without one (or with ``local``) it starts a
local Ray with ``--workers`` CPUs for the run (``local_cluster``): every process of it listens on
``127.0.0.1`` only and contacts nothing else, and all of them stop with the driver, even when
the driver is killed (``ray_head``, its guardian).
A task needs no shared filesystem: it rebuilds its demonstrations and loads the shipped
experts on the worker (deterministically, so the rows equal the local backend's on the same
machine type) and returns its rows through the object store; only the driver writes SQLite.
A task that dies with its worker is retried by Ray (``max_retries``); since the driver stores a
job's rows once, when its result arrives, a retry cannot duplicate rows.
"""

from __future__ import annotations

import ipaddress
import os
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from alice_il.experiments.backends import Job, OnDone, compute
from alice_il.experiments.config import ConfigError
from alice_il.experiments.ray_head import READY

#: Ray retries a task whose worker died this many times before the suite fails.
MAX_RETRIES = 2
THREAD_VARS = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "ALICE_IL_THREADS": "1"}
#: a local cluster shares this machine's files and CPU (OPENBLAS_CORETYPE: alice_il/blas.py)
LOCAL_VARS = ("ALICE_IL_DATA", "ALICE_IL_TRUST_PICKLE", "ALICE_IL_FIT_CACHE", "PYTHONPATH", "OPENBLAS_CORETYPE")
PROBE_TIMEOUT_S = 3.0
HEAD_START_TIMEOUT_S = 180.0
HEAD_STOP_TIMEOUT_S = 30.0
ADDRESS_FORMS = ("HOST:PORT of a Ray cluster's GCS (e.g. 10.0.0.1:6379 or [::1]:6379), auto (the cluster "
                 "`ray start` started on this machine) or local (a Ray on loopback for this run)")
_HOST_PORT = re.compile(r"(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?))"
                        r":(?P<port>[0-9]{1,5})")
#: an HTTP/2 client preface and an empty SETTINGS frame; a gRPC server answers with its SETTINGS
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _task(job: Job) -> list[dict[str, Any]]:
    import torch

    torch.set_num_threads(1)
    return compute(job)


def parse_address(named: str, what: str = "--address") -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets) as (host, port), or a one-line ConfigError."""
    m = _HOST_PORT.fullmatch(named)
    port = int(m["port"]) if m else 0
    if m is None or not 0 < port < 65536:
        hint = " (http://HOST:8265 is the dashboard's address, not the GCS's)" if "://" in named else ""
        raise ConfigError(f"{what} {named!r} is not an address: expected {ADDRESS_FORMS}{hint}")
    host = m["v6"] or m["host"]
    if m["v6"]:
        try:
            ipaddress.IPv6Address(host)
        except ValueError as e:
            raise ConfigError(f"{what} {named!r}: {host!r} is not an IPv6 address; expected {ADDRESS_FORMS}") from e
    return host, port


def _host_port(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _probe(host: str, port: int, named: str, what: str) -> None:
    """Raise a one-line ConfigError unless a gRPC server (a GCS) answers at host:port within seconds."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise ConfigError(f"{what} {named!r}: cannot resolve host {host!r} ({e.strerror}); "
                          "check the name or give the head node's IP address") from e
    tls = os.environ.get("RAY_USE_TLS", "").lower() in ("1", "true")
    errors = []
    for family, kind, proto, _, sockaddr in infos:
        try:
            with socket.socket(family, kind, proto) as s:
                s.settimeout(PROBE_TIMEOUT_S)
                s.connect(sockaddr)
                if tls:  # a TLS server does not speak plain HTTP/2; the TCP connect is the check
                    return
                s.sendall(_H2_PREFACE)
                head = s.recv(9)
        except OSError as e:
            errors.append(f"{sockaddr[0]}: {e.strerror or e or type(e).__name__}")
            continue
        if len(head) == 9 and head[3] == 4:  # a SETTINGS frame
            return
        raise ConfigError(f"{what} {named!r}: the server at {_host_port(host, port)} is not a Ray GCS (it does not answer "
                          "gRPC); give the GCS address `ray start --head` printed (default port 6379)")
    raise ConfigError(f"{what} {named!r}: no Ray cluster answers at {_host_port(host, port)} ({'; '.join(errors)}); "
                      "start it (`ray start --head`) or check the address")


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise ConfigError("--backend ray needs Ray: pip install 'alice-il[ray]' (or pip install ray)") from e
    return ray


def _running_cluster(what: str) -> str:
    """The address of the cluster Ray finds on this machine for ``auto``."""
    _import_ray()
    from ray._private.services import get_ray_address_from_environment

    try:
        found = get_ray_address_from_environment("auto", None)
    except ConnectionError as e:
        raise ConfigError(f"{what} 'auto': no running Ray cluster found on this machine; start one "
                          "(`ray start --head`), give HOST:PORT, or use local") from e
    return str(found)


def cluster_address(address: str | None) -> str | None:
    """The cluster to join as ``HOST:PORT`` — ``address``, else ``$RAY_ADDRESS`` — once it has one
    of the forms ``ADDRESS_FORMS`` and a gRPC server answers there within seconds; None for a
    local cluster (no address, or ``local``). A one-line ConfigError otherwise."""
    what, named = ("--address", address) if address is not None else ("$RAY_ADDRESS", os.environ.get("RAY_ADDRESS"))
    if named is None or named == "local" or (named == "" and what == "$RAY_ADDRESS"):
        return None
    if named == "auto":
        named = _running_cluster(what)
    host, port = parse_address(named, what)
    _probe(host, port, named, what)
    return _host_port(host, port)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _join(address: str, env: dict[str, str]) -> None:
    """``ray.init`` at ``address``. A loopback address stays loopback: Ray replaces one with this
    machine's outward address unless its ``ENABLE_RAY_CLUSTER`` is off while it connects."""
    import ray
    from ray._private import ray_constants

    loopback = _is_loopback(address.rsplit(":", 1)[0].strip("[]"))
    saved = getattr(ray_constants, "ENABLE_RAY_CLUSTER", True)
    if loopback:
        ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=False, configure_logging=False)
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved
    node_ip = ray.util.get_node_ip_address()
    if loopback and not _is_loopback(node_ip):  # a cluster started on this machine's outward address
        ray.shutdown()
        port = address.rsplit(":", 1)[1]
        raise ConfigError(f"the Ray cluster at {address} runs on this machine's address {node_ip}, not on loopback; "
                          f"name that address (--address {_host_port(node_ip, int(port))}) to join it anyway")


@dataclass(frozen=True)
class LocalCluster:
    address: str
    """The GCS address (``127.0.0.1:PORT``)."""
    pid: int
    """The guardian (``ray_head``): every process of the cluster descends from it."""


def _await_ready(head: subprocess.Popen[bytes], log: Any) -> str:
    """The GCS address the guardian reports, or a one-line ConfigError with its last words."""
    assert head.stdout is not None
    fd, line = head.stdout.fileno(), b""
    while not line.endswith(b"\n") and select.select([fd], [], [], HEAD_START_TIMEOUT_S)[0]:
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        line += chunk
    words = line.decode(errors="replace").split()
    if len(words) == 2 and words[0] == READY:
        return words[1]
    log.seek(0)
    said = [ln.strip() for ln in log.read().decode(errors="replace").splitlines() if ln.strip()]
    try:
        rc: int | None = head.wait(1)
    except subprocess.TimeoutExpired:
        rc = None
    why = said[-1] if said else f"no answer within {HEAD_START_TIMEOUT_S:.0f} s" if rc is None else f"exit code {rc}"
    raise ConfigError(f"--backend ray: the local Ray did not start: {why}")


def _stop(head: subprocess.Popen[bytes]) -> None:
    assert head.stdin is not None
    head.stdin.close()
    try:
        head.wait(HEAD_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()


@contextmanager
def local_cluster(workers: int) -> Iterator[LocalCluster]:
    """A one-node Ray with ``workers`` CPUs on loopback, joined by this process for the block.

    Its guardian (``python -m alice_il.experiments.ray_head``, in a session of its own) starts
    it and stops every process of it when this block ends or this process dies."""
    env = dict(THREAD_VARS)
    for var in LOCAL_VARS:
        if os.environ.get(var):
            env[var] = os.environ[var]
    with tempfile.TemporaryFile() as log:
        head = subprocess.Popen([sys.executable, "-m", "alice_il.experiments.ray_head", str(max(1, workers))],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, start_new_session=True,
                                bufsize=0)
        try:
            address = _await_ready(head, log)
            _join(address, env)
            try:
                yield LocalCluster(address, head.pid)
            finally:
                import ray

                ray.shutdown()
        finally:
            _stop(head)


@contextmanager
def session(address: str | None, workers: int) -> Iterator[None]:
    """Connected to Ray for the block: the Ray this process already joined, the cluster at
    ``cluster_address(address)``, or a ``local_cluster``."""
    ray = _import_ray()
    if ray.is_initialized():
        yield
        return
    remote = cluster_address(address)
    if remote is None:
        with local_cluster(workers):
            yield
        return
    _join(remote, dict(THREAD_VARS))
    try:
        yield
    finally:
        ray.shutdown()


def run_ray(jobs: Sequence[Job], on_done: OnDone, *, address: str | None = None, workers: int = 1) -> None:
    if not jobs:
        return
    with session(address, workers):
        import ray

        task = ray.remote(_task).options(num_cpus=1, max_retries=MAX_RETRIES)
        index = {task.remote(job): i for i, job in enumerate(jobs)}
        pending = list(index)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    on_done(index[ref], ray.get(ref))  # raises the task's exception here
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
