#!/usr/bin/python3
"""`gyro-sim lot --scheduler` (tools/lot/lot_dask.py) on a real local Dask cluster.

  test_lot_dask.py GYRO_SIM SOURCE_DIR WORK_DIR [unittest args]

Starts a dask-scheduler (loopback, a port of its choosing, no dashboard) and two
dask-worker processes (--nthreads 1, --no-nanny: a killed worker is a real loss), each
its own process, waits until both registered and stops them all at the end, also when a
case fails. The lot is config/lot-paper.toml with fewer devices. Cases:

  a  the Dask run's devices.csv is byte-identical to the embedded run's
     (gyro-sim lot --jobs 2) and its summary.json agrees (everything but the embedded
     run's "run" timing block: yield, its interval, failures by reason, ...);
  b  one worker SIGKILLed while it runs a batch: exit 0, every device exactly once,
     the rows byte-identical to the embedded run's, the lost batch run again (the
     scheduler's transition log), the worker's gyro-sim gone with it;
  c  no scheduler on the port, a non-routable address, an unknown host: exit 2 with
     "gyro-sim lot: error: cannot reach the Dask scheduler at ADDR: ..." within 20 s,
     no traceback;
  d  a batch whose gyro-sim fails (a wrapper around the real binary failing for one
     batch): exit 1 naming the batch and gyro-sim's stderr; a bad lot file: exit 2;
  e  no --batch: the automatic size (at least 4 tasks per worker), rows identical;
  f  --set overrides (lot.devices, lot.seed) reach every gyro-sim: rows identical to
     the embedded run's with the same overrides.

Every process started is waited for with a timeout (a hang fails the case) and its exit
code checked.
"""
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import unittest
from pathlib import Path

GYRO_SIM = SOURCE = WORK = None
DEVICES = 48
CLUSTER = None
EMBEDDED = None  # (devices.csv bytes, summary dict, wall s) of the embedded run
UNREACHABLE = None  # case c's runs, started with the cluster


def small_lot(path, devices, seed=None):
    """config/lot-paper.toml with `devices` (and optionally `seed`) replaced in [lot]."""
    text = (SOURCE / "config/lot-paper.toml").read_text()
    m = re.search(r"(?ms)^\[lot\]\s*$(.*?)(?=^\[|\Z)", text)
    if not m:
        raise AssertionError("config/lot-paper.toml has no [lot] table")
    body = m.group(1)
    body, n = re.subn(r"(?m)^devices\s*=.*$", f"devices = {devices}", body)
    if n == 0:
        body = f"\ndevices = {devices}" + body
    if seed is not None:
        body, n = re.subn(r"(?m)^seed\s*=.*$", f"seed = {seed}", body)
        if n == 0:
            body = f"\nseed = {seed}" + body
    path.write_text(text[:m.start(1)] + body + text[m.end(1):])
    return path


def run(cmd, timeout, **kw):
    """Runs cmd to its end (killing its process group after `timeout` s: a hang fails)."""
    t0 = time.monotonic()
    p = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         errors="replace", start_new_session=True, **kw)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        raise AssertionError(f"{cmd[:3]}... did not finish within {timeout} s (killed)\nstdout:\n{out}\nstderr:\n{err}")
    return p.returncode, out, err, time.monotonic() - t0


def start_unreachable():
    """Case c's three runs, started at once in threads (they need no cluster, and the
    non-routable one takes its connect timeout): (addresses, {address: run()}, threads)."""
    with socket.socket() as s:  # a port nothing listens on (bound, never listened, closed)
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    addrs = [f"tcp://127.0.0.1:{free}", "tcp://10.255.255.1:8786", "tcp://no-such-host.invalid:8786"]
    results = {}

    def one(addr, i):
        results[addr] = run([GYRO_SIM, "lot", WORK / "lot.toml", "--out", WORK / f"dask_c{i}", "--scheduler", addr],
                            30)

    threads = [threading.Thread(target=one, args=(a, i), daemon=True) for i, a in enumerate(addrs)]
    for t in threads:
        t.start()
    return addrs, results, threads


def setUpModule():
    global CLUSTER, EMBEDDED, UNREACHABLE
    shutil.rmtree(WORK, ignore_errors=True)  # nothing left from an earlier run counts
    WORK.mkdir(parents=True)
    lot = small_lot(WORK / "lot.toml", DEVICES)
    UNREACHABLE = start_unreachable()
    sys.path.insert(0, str(SOURCE / "tools/lot"))
    from local_cluster import Cluster
    CLUSTER = Cluster(WORK)
    try:
        CLUSTER.start(workers=2, timeout=60)
        rc, out, err, wall = run([GYRO_SIM, "lot", lot, "--out", WORK / "embedded", "--jobs", "2"], 120)
        if rc != 0:
            raise AssertionError(f"embedded run: exit {rc}\n{err[-3000:]}")
        EMBEDDED = ((WORK / "embedded/devices.csv").read_bytes(),
                    json.loads((WORK / "embedded/summary.json").read_text()), wall)
        print(f"\nembedded run (--jobs 2): {DEVICES} devices in {wall:.2f} s; {(out.strip().splitlines() or [''])[0]}",
              flush=True)
    except BaseException:
        CLUSTER.stop()
        raise


def tearDownModule():
    if CLUSTER is not None:
        CLUSTER.stop()


def without_run(summary):
    return {k: v for k, v in summary.items() if k != "run"}


def gyro_sim_children(pid):
    """The pids of the `gyro-sim lot ... --rows-only` processes whose parent is pid (/proc)."""
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                cmdline = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid and b"--rows-only" in cmdline:
                kids.append(int(d.name))
    return kids


def alive(pid):
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


class LotDask(unittest.TestCase):
    def check_rows_once(self, csv_bytes):
        lines = csv_bytes.decode().splitlines()
        self.assertTrue(lines[0].startswith("index"), lines[0])
        idx = [int(l.split(",", 1)[0]) for l in lines[1:]]
        self.assertEqual(idx, list(range(DEVICES)), "every device exactly once, sorted")

    def check_same_as_embedded(self, out):
        rows = (out / "devices.csv").read_bytes()
        self.check_rows_once(rows)
        self.assertEqual(rows, EMBEDDED[0], "devices.csv differs from the embedded run's")
        summary = json.loads((out / "summary.json").read_text())
        for key in ("yield", "passed", "devices", "failures", "yield_ci95"):
            self.assertEqual(summary.get(key), EMBEDDED[1].get(key), key)
        self.assertEqual(without_run(summary), without_run(EMBEDDED[1]))
        self.assertEqual(summary["run"]["engine"], "dask")
        self.assertEqual(sum(summary["run"]["batches_by_worker"].values()), summary["run"]["batches"])
        for png in (WORK / "embedded").glob("*.png"):
            self.assertTrue((out / png.name).is_file(), f"no {png.name} from the Dask run")

    def test_a_same_as_embedded(self):
        out = WORK / "dask_a"
        rc, stdout, err, wall = run([GYRO_SIM, "lot", WORK / "lot.toml", "--out", out, "--scheduler",
                                     CLUSTER.address, "--batch", "3"], 120)
        self.assertEqual(rc, 0, err[-3000:])
        self.assertRegex(err, rf"lot-dask: {DEVICES} devices in 16 batches of 3 on {re.escape(CLUSTER.address)}")
        self.assertRegex(err, r"lot-dask: batches 16/16, devices 48/48")
        self.check_same_as_embedded(out)
        print(f"\n(a) Dask, 2 workers, 16 batches of 3: {DEVICES} devices in {wall:.2f} s (whole command); "
              f"identical rows; {err.strip().splitlines()[-1]}", flush=True)

    def test_b_worker_killed(self):
        out = WORK / "dask_b"
        victim = CLUSTER.procs["w1"]
        self.assertIn("w1", CLUSTER.workers())
        t_start = time.time()
        p = subprocess.Popen([str(GYRO_SIM), "lot", str(WORK / "lot.toml"), "--out", str(out), "--scheduler",
                              CLUSTER.address, "--batch", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
        err_lines, killed = [], {}

        def read_err():
            for line in p.stderr:
                err_lines.append(line)
                m = re.search(r"batches (\d+)/(\d+)", line)
                if m and not killed and int(m.group(1)) >= 3:
                    self.kill_when_busy(victim, killed, int(m.group(1)), int(m.group(2)))

        reader = threading.Thread(target=read_err, daemon=True)
        reader.start()
        try:
            stdout = p.stdout.read()
            p.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            self.fail("the Dask run did not finish within 120 s after the kill")
        reader.join(timeout=10)
        p.stdout.close()
        p.stderr.close()
        err = "".join(err_lines)
        wall = time.time() - t_start
        self.assertTrue(killed, f"the worker was never killed (no progress line with >= 3 batches?)\n{err}")
        self.assertIsNone(killed.get("error"), killed.get("error"))
        self.assertEqual(p.returncode, 0, err[-3000:])
        self.assertEqual(victim.wait(timeout=10), -signal.SIGKILL)
        self.assertLess(killed["done"], killed["total"], "the kill came after the last batch")
        self.check_same_as_embedded(out)
        # The batch the worker was running went to another worker and ran again there.
        reruns = CLUSTER.client().run_on_scheduler(count_processing, t_start)
        again = {k: n for k, n in reruns.items() if n > 1}
        self.assertTrue(again, f"no batch was run twice: {reruns}")
        for pid in killed["gyro_sim"]:
            t0 = time.monotonic()
            while alive(pid) and time.monotonic() - t0 < 10:
                time.sleep(0.1)
            self.assertFalse(alive(pid), f"the killed worker's gyro-sim {pid} still runs")
        self.assertNotIn("w1", CLUSTER.workers())
        print(f"\n(b) worker w1 SIGKILLed after {killed['done']}/{killed['total']} batches while running "
              f"gyro-sim {killed['gyro_sim']}: exit 0 in {wall:.2f} s, {DEVICES} devices once each, rows identical; "
              f"batches run twice: {len(again)} ({', '.join(k.rsplit('-', 2)[1] for k in again)} as first index); "
              f"{err.strip().splitlines()[-1]}", flush=True)

    @staticmethod
    def kill_when_busy(victim, killed, done, total):
        """SIGKILL the worker once it runs a gyro-sim (a batch in flight is then lost)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10:
            kids = gyro_sim_children(victim.pid)
            if kids:
                os.kill(victim.pid, signal.SIGKILL)
                killed.update(done=done, total=total, gyro_sim=kids)
                return
            time.sleep(0.005)
        killed.update(error="the worker ran no gyro-sim for 10 s", done=done, total=total, gyro_sim=[])

    def test_c_unreachable_scheduler(self):
        addrs, results, threads = UNREACHABLE
        for t in threads:
            t.join(timeout=60)
        for addr in addrs:
            self.assertIn(addr, results, f"{addr}: no result (the run raised: see above)")
            rc, out, err, wall = results[addr]
            self.assertEqual(rc, 2, f"{addr}: {err}")
            self.assertRegex(err, rf"(?m)^gyro-sim lot: error: cannot reach the Dask scheduler at {re.escape(addr)}: \S")
            self.assertNotIn("Traceback", err)
            self.assertLess(wall, 20.0, addr)
            self.assertFalse((WORK / f"dask_c{addrs.index(addr)}" / "devices.csv").exists())
            print(f"\n(c) {addr}: exit 2 in {wall:.1f} s: {err.strip().splitlines()[-1]}", flush=True)

    def test_d_batch_failure_and_bad_lot(self):
        wrapper = WORK / "gyro-sim-fails-at-6"
        wrapper.write_text("#!/bin/sh\n"
                           "case \" $* \" in *\" --first 6 \"*) echo 'gyro-sim: error: injected failure' >&2; exit 3;; esac\n"
                           f"exec '{GYRO_SIM}' \"$@\"\n")
        wrapper.chmod(0o755)
        rc, out, err, wall = run(["/usr/bin/python3", SOURCE / "tools/lot/lot_dask.py", WORK / "lot.toml", "--out",
                                  WORK / "dask_d", "--scheduler", CLUSTER.address, "--batch", "3",
                                  "--gyro-sim", wrapper], 120)
        self.assertEqual(rc, 1, err)
        self.assertRegex(err, r"gyro-sim lot: error: batch first=6 count=3 \(devices 6..8\) failed: .*gyro-sim exit 3")
        self.assertIn("gyro-sim: error: injected failure", err)
        self.assertNotIn("Traceback", err)
        self.assertFalse((WORK / "dask_d/devices.csv").exists())
        failed = [l for l in err.splitlines() if l.startswith("gyro-sim lot: error:")][0]
        bad = WORK / "bad.toml"
        bad.write_text("[lot]\ndevices = -3\n")
        rc, out, err, wall = run([GYRO_SIM, "lot", bad, "--out", WORK / "dask_bad", "--scheduler", CLUSTER.address],
                                 60)
        self.assertEqual(rc, 2, err)
        self.assertRegex(err, r"gyro-sim: error: .*bad.toml.*devices")
        print(f"\n(d) a failing batch: exit 1, {failed[:110]}...; a bad lot: exit 2, {err.strip().splitlines()[-1]}",
              flush=True)

    def test_e_automatic_batch(self):
        """No --batch (what gyro-sim passes without one): about 1.5 s a task, but at least
        4 tasks per worker (one worker is left after case b: at most 12 devices a task)."""
        workers = len(CLUSTER.workers())
        out = WORK / "dask_e"
        rc, stdout, err, wall = run([GYRO_SIM, "lot", WORK / "lot.toml", "--out", out, "--scheduler",
                                     CLUSTER.address], 120)
        self.assertEqual(rc, 0, err[-3000:])
        m = re.search(rf"lot-dask: {DEVICES} devices in (\d+) batches of (\d+) on .*\((\d+) workers now", err)
        self.assertTrue(m, err)
        batches, batch = int(m.group(1)), int(m.group(2))
        self.assertEqual(int(m.group(3)), workers)
        self.assertGreaterEqual(batches, 4 * workers)
        self.assertEqual(batches, -(-DEVICES // batch))
        self.check_same_as_embedded(out)
        print(f"\n(e) no --batch on {workers} worker(s): {batches} batches of {batch}, rows identical, "
              f"{wall:.2f} s", flush=True)

    def test_f_set_overrides(self):
        """--set reaches every gyro-sim of the Dask run (the device count too): the rows
        are the embedded run's with the same overrides."""
        sets = ["--set", "lot.devices=20", "--set", "lot.seed=5"]
        rc, _, err, _ = run([GYRO_SIM, "lot", WORK / "lot.toml", "--out", WORK / "embedded_f", "--jobs", "2"] + sets,
                            120)
        self.assertEqual(rc, 0, err[-3000:])
        rc, _, err, wall = run([GYRO_SIM, "lot", WORK / "lot.toml", "--out", WORK / "dask_f", "--scheduler",
                                CLUSTER.address, "--batch", "4"] + sets, 120)
        self.assertEqual(rc, 0, err[-3000:])
        self.assertRegex(err, r"lot-dask: 20 devices in 5 batches of 4")
        rows = (WORK / "dask_f/devices.csv").read_bytes()
        self.assertEqual(rows, (WORK / "embedded_f/devices.csv").read_bytes())
        self.assertNotEqual(rows.splitlines()[1], EMBEDDED[0].splitlines()[1], "lot.seed=5 drew the same device 0")
        a = json.loads((WORK / "dask_f/summary.json").read_text())
        b = json.loads((WORK / "embedded_f/summary.json").read_text())
        self.assertEqual(without_run(a), without_run(b))
        self.assertEqual(a["devices"], 20)
        print(f"\n(f) --set lot.devices=20 --set lot.seed=5: 5 batches of 4, rows identical to the embedded run's "
              f"with the same overrides, {wall:.2f} s", flush=True)


def count_processing(since, dask_scheduler=None):
    """On the scheduler: {batch key: times it went to 'processing'} since `since`."""
    counts = {}
    for key, start, finish, *_rest, stamp in dask_scheduler.transition_log:
        if isinstance(key, str) and key.startswith("gyro-lot-") and finish == "processing" and stamp >= since:
            counts[key] = counts.get(key, 0) + 1
    return counts


if __name__ == "__main__":
    if len(sys.argv) < 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    GYRO_SIM, SOURCE, WORK = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve(), Path(sys.argv[3]).resolve()
    unittest.main(argv=[sys.argv[0]] + sys.argv[4:], verbosity=2)
