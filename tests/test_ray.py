"""Suites on Ray give the same rows as the local backend; the driver alone writes the store. A local
Ray listens on loopback only and stops with its driver; a bad cluster address fails in one line."""

from __future__ import annotations

import csv
import ipaddress
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from alice_il.experiments import ray_backend
from alice_il.experiments.bench import run_suite
from alice_il.experiments.config import ConfigError
from alice_il.experiments.store import Store

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")  # ships with Ray

SUITE = ('description = "tiny"\nseeds = 3\n[defaults]\ndemos = 3\nsteps = 200\neval_episodes = 2\nheldout = 1\n'
         'hide = [1]\nnoise = 0.3\n[[grid]]\nenv = "CartPole-v1"\nalgo = ["bc", "dagger"]\n'
         '[[grid]]\nenv = "CartPole-v1"\nalgo = "dagger"\nparams = { rounds = 1, episodes = 2 }\n')
TIMING = ("wall_s", "group_train_s")
SRC = str(Path(ray_backend.__file__).parents[2])


def _table(out: Path) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader((out / "results.csv").open())]


def _tree(pid: int) -> list[Any]:
    root = psutil.Process(pid)
    return [root, *root.children(recursive=True)]


def _loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%")[0])
    mapped = getattr(addr, "ipv4_mapped", None)
    return (mapped or addr).is_loopback


def _connections(p: Any) -> list[Any]:
    """The inet sockets of ``p``; none once it has exited (Ray starts short-lived helpers too)."""
    try:
        return list(p.net_connections(kind="inet"))
    except psutil.NoSuchProcess:
        return []


def _non_loopback_sockets(procs: list[Any]) -> list[str]:
    """Every socket of ``procs`` bound to, listening on or connected to a non-loopback address."""
    bad = []
    for p in procs:
        for c in _connections(p):
            bound = c.laddr and c.laddr.port and (c.status == psutil.CONN_LISTEN or c.type == socket.SOCK_DGRAM)
            if (bound and not _loopback(c.laddr.ip)) or (c.raddr and not _loopback(c.raddr.ip)):
                bad.append(f"{p.pid}: {c.laddr} -> {c.raddr or '-'} {c.status}")
    return bad


def test_ray_rows_equal_local_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench path starts its own local Ray: every process of it is on loopback, and none is left
    once the suite is done. On Ray each seed is its own job (``seeds_per_job=1``), locally each cell
    is one: the rows are the same."""
    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE)
    seen: dict[str, Any] = {}
    real_cluster = ray_backend.local_cluster

    @contextmanager
    def watched(workers: int) -> Iterator[ray_backend.LocalCluster]:
        with real_cluster(workers) as cluster:
            yield cluster
            seen["tree"] = _tree(cluster.pid)  # after the jobs ran: GCS, raylet, agents, workers
            seen["listening"] = [c for p in seen["tree"] for c in _connections(p) if c.status == psutil.CONN_LISTEN]
            seen["bad"] = _non_loopback_sockets([*seen["tree"], psutil.Process()])
            seen["address"] = cluster.address
            seen["probe"] = ray_backend.cluster_address(cluster.address)  # a real GCS passes the probe

    monkeypatch.setattr(ray_backend, "local_cluster", watched)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    tables = {}
    for backend, workers in (("local", 1), ("ray", 2)):
        monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / f"data-{backend}"))
        store = Store()
        out = run_suite(str(suite), out=tmp_path / backend, progress=False, workers=workers, backend=backend,
                        store=store, seeds_per_job=1 if backend == "ray" else None)  # 9 jobs on Ray, 3 locally
        assert len(store.rows("tiny")) == 9  # 3 cells x 3 seeds, written once by the driver
        store.close()
        tables[backend] = _table(out)
    assert len(tables["local"]) == 9 and tables["ray"] == tables["local"]
    assert len(seen["listening"]) >= 3 and seen["bad"] == []  # GCS, raylet, workers...: all on loopback
    assert seen["address"].startswith("127.0.0.1:") and seen["probe"] == seen["address"]
    _, alive = psutil.wait_procs(seen["tree"], timeout=15)
    assert alive == [], f"left running after the suite: {alive}"
    # a resumed Ray run computes nothing: every row is read back from the store
    monkeypatch.setattr(ray_backend, "run_ray", lambda *a, **k: pytest.fail("a stored row was recomputed on Ray"))
    run_suite(str(suite), out=tmp_path / "ray", progress=False, workers=2, backend="ray")


DRIVER = """
import sys
import ray
from alice_il.experiments import ray_backend
with ray_backend.local_cluster(1) as cluster:
    ray.get(ray.remote(lambda: 0).remote())  # a worker is up too
    print(cluster.pid, flush=True)
    sys.stdin.read()
"""


def test_local_cluster_dies_with_a_killed_driver(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]),
           "ALICE_IL_DATA": str(tmp_path)}
    env.pop("RAY_ADDRESS", None)
    driver = subprocess.Popen([sys.executable, "-c", DRIVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              env=env, text=True)
    tree = []
    try:
        assert driver.stdout is not None and select.select([driver.stdout], [], [], 300)[0], "no cluster started"
        tree = _tree(int(driver.stdout.readline()))
        assert len(tree) >= 5  # guardian, GCS, raylet, agents, a worker
        assert _non_loopback_sockets(tree) == []
        driver.kill()
        driver.wait()
        _, alive = psutil.wait_procs(tree, timeout=15)
        assert alive == [], f"left running after the driver was killed: {alive}"
    finally:
        driver.kill()
        for p in tree:
            if p.is_running():
                os.kill(p.pid, signal.SIGKILL)


ORPHANING = """
import subprocess, sys
from alice_il.experiments.ray_head import _become_subreaper, _kill_descendants
_become_subreaper()
# a child starts a process in a session of its own and exits, orphaning it (as a dead raylet does its workers)
sleeper = "import time; time.sleep(600)"
spawn = ("import subprocess, sys; print(subprocess.Popen([sys.executable, '-c', " + repr(sleeper) + "], "
         "start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).pid)")
print(subprocess.run([sys.executable, "-c", spawn], capture_output=True, text=True).stdout.strip(), flush=True)
_kill_descendants()
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a child subreaper is Linux's")
def test_guardian_kills_orphaned_descendants() -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", ORPHANING], capture_output=True, text=True, timeout=60, env=env)
    orphan = int(done.stdout.split()[0])
    try:
        assert not psutil.pid_exists(orphan), "an orphaned descendant outlived the guardian"
    finally:
        if psutil.pid_exists(orphan):
            os.kill(orphan, signal.SIGKILL)


@pytest.fixture(scope="module")
def not_a_gcs() -> Iterator[int]:
    """A loopback port where an HTTP server answers (as Ray's dashboard would), not a gRPC one."""
    srv = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            with conn:
                conn.recv(1024)
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")

    threading.Thread(target=serve, daemon=True).start()
    yield srv.getsockname()[1]
    srv.close()


CLI_CASES = {  # name: (arguments after the suite, what the error names)
    "closed-port": (["--backend", "ray", "--address", "127.0.0.1:1"], "no Ray cluster answers at 127.0.0.1:1"),
    "malformed": (["--backend", "ray", "--address", "foo:bar:baz"], "is not an address"),
    "empty": (["--backend", "ray", "--address", ""], "'' is not an address"),
    "url": (["--backend", "ray", "--address", "http://127.0.0.1:8265"], "the dashboard's address"),
    "no-port": (["--backend", "ray", "--address", "127.0.0.1"], "is not an address"),
    "port-range": (["--backend", "ray", "--address", "127.0.0.1:70000"], "is not an address"),
    "bad-ipv6": (["--backend", "ray", "--address", "[12345::1]:6379"], "is not an IPv6 address"),
    "not-a-gcs": (["--backend", "ray", "--address", "127.0.0.1:{not_a_gcs}"], "is not a Ray GCS"),
    "local-backend": (["--address", "127.0.0.1:6379"], "add --backend ray"),
    "local-backend-explicit": (["--backend", "local", "--address", "auto"], "add --backend ray"),
}
RUN_CASES = """
import contextlib, io, json, sys
from alice_il import cli
out = {}
for name, args in json.loads(sys.argv[1]).items():
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = cli.main(["bench", sys.argv[2], "--quiet", *args])
    out[name] = [rc, err.getvalue()]
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def cli_errors(tmp_path_factory: pytest.TempPathFactory, not_a_gcs: int) -> dict[str, tuple[int, str]]:
    """Every bad-address case through ``alice-il bench``, in one subprocess (its timeout: none may hang)."""
    tmp = tmp_path_factory.mktemp("ray-address")
    suite = tmp / "tiny.toml"
    suite.write_text(SUITE)
    cases = {k: [a.format(not_a_gcs=not_a_gcs) for a in args] for k, (args, _) in CLI_CASES.items()}
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]),
           "ALICE_IL_DATA": str(tmp / "data")}
    env.pop("RAY_ADDRESS", None)
    done = subprocess.run([sys.executable, "-c", RUN_CASES, json.dumps(cases), str(suite)], env=env,
                          capture_output=True, text=True, timeout=240, check=True)
    assert not (tmp / "data" / "reports").exists()  # nothing ran
    return {k: (rc, err) for k, (rc, err) in json.loads(done.stdout.splitlines()[-1]).items()}


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_bad_address_fails_in_one_line(case: str, cli_errors: dict[str, tuple[int, str]]) -> None:
    rc, err = cli_errors[case]
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert CLI_CASES[case][1] in err, err


def test_unresolvable_host_fails_in_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_dns(*_: object, **__: object) -> None:  # no resolver is asked: tests contact loopback only
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_dns)
    with pytest.raises(ConfigError, match=r"--address 'no-such-head.invalid:6379': cannot resolve host"):
        ray_backend.cluster_address("no-such-head.invalid:6379")


@pytest.mark.parametrize("env, expected", [(None, None), ("", None), ("local", None), ("foo:bar:baz", ConfigError)])
def test_ray_address_variable(env: str | None, expected: object, monkeypatch: pytest.MonkeyPatch) -> None:
    """``$RAY_ADDRESS`` is validated like --address (and named in the error); unset, empty or
    ``local`` means a local cluster."""
    if env is None:
        monkeypatch.delenv("RAY_ADDRESS", raising=False)
    else:
        monkeypatch.setenv("RAY_ADDRESS", env)
    if expected is ConfigError:
        with pytest.raises(ConfigError, match=r"^\$RAY_ADDRESS 'foo:bar:baz' is not an address"):
            ray_backend.cluster_address(None)
    else:
        assert ray_backend.cluster_address(None) is None
    assert ray_backend.cluster_address("local") is None


def test_named_remote_address_is_allowed(monkeypatch: pytest.MonkeyPatch) -> None:
    """A non-loopback cluster named explicitly is the user's own: it is probed, not refused (the probe
    is stubbed here, so the test contacts nothing)."""
    probed = []
    monkeypatch.setattr(ray_backend, "_probe", lambda host, port, *_: probed.append((host, port)))
    assert ray_backend.cluster_address("10.0.0.1:6379") == "10.0.0.1:6379"
    assert ray_backend.cluster_address("[fd00::1]:6379") == "[fd00::1]:6379"
    assert probed == [("10.0.0.1", 6379), ("fd00::1", 6379)]


@pytest.mark.slow
def test_the_guides_loopback_cluster_listens_on_loopback_only_and_stops_by_its_process() -> None:
    """The user's step of docs/guides/cluster.md: start the guardian, join it, run a task; every
    socket of the cluster is loopback (``ss``), and closing the guardian's stdin ends every process
    it started (``tools/ray_loopback.py``, about 30 s)."""
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(root / "tools" / "ray_loopback.py"), "--cpus", "1"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
