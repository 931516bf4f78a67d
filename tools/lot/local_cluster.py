#!/usr/bin/python3
"""A local Dask cluster of separate processes, for tests/lot/test_lot_dask.py and
bench_scaling.py: a dask-scheduler on the loopback (a port of its choosing, written to
WORK/scheduler.json; no dashboard) and dask-workers with --nthreads 1 and --no-nanny (a
killed worker is then a real loss: no nanny restarts it), each in a session of its own
and with its log in WORK/NAME.log. Dask's statistical profiler is off
(DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False: it samples every 10 ms, which cost
an idle worker 4 % of a core and a busy one about 6 % here). stop() ends every process
it started (SIGTERM, then SIGKILL after 15 s), by pid.
"""
import json
import os
import signal
import subprocess
import time
from pathlib import Path


class Cluster:
    """A dask-scheduler and dask-workers, each a process of its own session."""

    def __init__(self, work):
        self.work = work
        self.procs = {}
        self.logs = {}

    def _start(self, name, cmd):
        log = open(self.work / f"{name}.log", "w")
        self.logs[name] = log
        env = dict(os.environ, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            start_new_session=True, env=env)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self, workers=2, timeout=60):
        sched_file = self.work / "scheduler.json"
        sched_file.unlink(missing_ok=True)
        self._start("scheduler", ["/usr/bin/dask-scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--no-dashboard", "--scheduler-file", str(sched_file)])
        t0 = time.monotonic()
        while not sched_file.exists() or not sched_file.read_text().strip():
            self._check_alive("scheduler")
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"dask-scheduler wrote no {sched_file} within {timeout} s")
            time.sleep(0.2)
        self.address = json.loads(sched_file.read_text())["address"]
        for i in range(1, workers + 1):
            self.start_worker(f"w{i}")
        self.wait_workers(workers, timeout - (time.monotonic() - t0))

    def start_worker(self, name):
        self._start(name, ["/usr/bin/dask-worker", self.address, "--nthreads", "1", "--no-nanny",
                           "--no-dashboard", "--name", name, "--local-directory", str(self.work / name)])

    def client(self):
        from distributed import Client
        if getattr(self, "_client", None) is None:
            self._client = Client(self.address, timeout=20, set_as_default=False)
        return self._client

    def workers(self):
        """{name: address} of the workers the scheduler knows now."""
        info = self.client().scheduler_info()["workers"]
        return {w["name"]: addr for addr, w in info.items()}

    def wait_workers(self, n, timeout):
        t0 = time.monotonic()
        while len(self.workers()) < n:
            for name in self.procs:
                self._check_alive(name)
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"{len(self.workers())} of {n} dask-workers registered within {timeout:.0f} s")
            time.sleep(0.2)

    def cpu_seconds(self, name):
        """(own, reaped children's) CPU seconds of process `name` so far (/proc/PID/stat)."""
        fields = Path(f"/proc/{self.procs[name].pid}/stat").read_text().rsplit(")", 1)[1].split()
        tick = os.sysconf("SC_CLK_TCK")
        return (int(fields[11]) + int(fields[12])) / tick, (int(fields[13]) + int(fields[14])) / tick

    def _check_alive(self, name):
        rc = self.procs[name].poll()
        if rc is not None:
            raise AssertionError(f"{name} exited with {rc}:\n{(self.work / f'{name}.log').read_text()[-3000:]}")

    def stop(self):
        if getattr(self, "_client", None) is not None:
            try:
                self._client.close(timeout=10)
            except Exception:
                pass
        for name, p in reversed(list(self.procs.items())):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for name, p in self.procs.items():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=15)
            self.logs[name].close()
