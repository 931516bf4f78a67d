#!/usr/bin/python3
"""A `gyro-sim lot` study on a Dask cluster (python3-distributed, Debian 12's dask 2022.12).

  lot_dask.py LOT.toml --out DIR --scheduler tcp://HOST:PORT --gyro-sim /ABS/PATH/gyro-sim
              [--batch B] [--set TABLE.KEY=VALUE]... [--connect-timeout S] [--batch-timeout S] [--quiet]

`gyro-sim lot LOT.toml --out DIR --scheduler ADDR [--batch B]` runs this script; it can
also be run by hand. The devices 0..devices-1 (`[lot] devices` in LOT.toml) are split into
batches of B devices, one Dask task per batch. Each task runs, on its worker,

  gyro-sim lot LOT.toml --first A --count N --rows-only --jobs 1 --out TMPDIR

checks its exit code and returns the CSV text; the rows are the embedded run's rows,
byte for byte. The client keeps each batch once (by its first index), checks that every
index 0..devices-1 came back exactly once, writes DIR/devices.csv (the header once, the
rows sorted by index) and runs `gyro-sim lot-summary LOT.toml --rows DIR/devices.csv
--out DIR` for DIR/summary.json and the plots: the code the embedded run ends with.
It then adds summary.json's "run" block (engine "dask", the batches by worker, the time).

Before it reaches the cluster it runs devices 0..3 here: a bad lot file is then exit 2
with gyro-sim's own message, and their time per device (gyro-sim's start included) sets
the default B: about 1.5 s of work a task, but at least 4 tasks per worker.

The workers need the gyro-sim binary at the same absolute path as this machine (a
shared file system, e.g. an NFS-mounted build tree, or the same install on every
machine); a worker that cannot find it fails its task with a message naming the worker
and the path. The lot file's text travels with each task, so the workers need not see
LOT.toml itself. Each batch's key is derived from the lot file's digest, the binary's
path and the batch's range, so a re-run of a batch (Dask re-runs the tasks of a lost
worker by itself) is the same task.

Exit codes: 0 when the study completed (devices failing the spec are a result, not an
error); 1 when a batch failed (the batch and gyro-sim's stderr are printed), a batch's
rows are wrong, the scheduler was lost mid-run or lot-summary failed; 2 on bad input
(the lot file, the arguments) or when the scheduler cannot be reached within
--connect-timeout (default 10 s; one line saying why: refused, unknown host, no answer).
Progress goes to stderr (batches done / total, devices/s), none with --quiet. A
cluster with no worker yet is said so; the batches then wait for one.
"""
import argparse
import hashlib
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

PROG = "gyro-sim lot"
DEFAULT_BATCH_S = 1.5       # aim of the automatic batch size: 1-2 s a task
CHECK_DEVICES = 4           # the local check runs devices 0..3 (per-device time, gyro-sim's start shared)


class Fail(Exception):
    """An error reported as one line `gyro-sim lot: error: ...` with an exit code."""

    def __init__(self, message, rc):
        super().__init__(message)
        self.rc = rc


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="lot_dask.py", description=__doc__.split("\n")[0])
    ap.add_argument("lot", help="the lot file (TOML)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--scheduler", required=True, help="the Dask scheduler, tcp://HOST:PORT")
    ap.add_argument("--gyro-sim", required=True, dest="gyro_sim",
                    help="absolute path of the gyro-sim binary (the same on every worker)")
    ap.add_argument("--batch", type=int, default=0,
                    help="devices per task (0: automatic, about 1 s of work per task)")
    ap.add_argument("--connect-timeout", type=float, default=10.0,
                    help="seconds to reach the scheduler (default 10)")
    ap.add_argument("--batch-timeout", type=float, default=600.0,
                    help="seconds one batch may take on its worker before it fails (default 600)")
    ap.add_argument("--set", action="append", default=[], dest="sets", metavar="TABLE.KEY=VALUE",
                    help="an override of the lot file, passed to every gyro-sim (repeatable)")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return ap.parse_args(argv)


def read_lot(path, gyro_sim, sets):
    """The lot file's bytes and its device count; Fail(2) on unreadable or bad input.

    `--set lot.devices=N` wins (the last one; gyro-sim checks the value, in the local
    check); a lot file without [lot] devices has gyro-sim's default (`gyro-sim lot
    --print-config`)."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise Fail(f"{path}: cannot open: {e.strerror}", 2)
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise Fail(f"{path}: {e}", 2)
    head = doc.get("lot", {})
    devices = head.get("devices") if isinstance(head, dict) else None
    for o in sets:
        key, eq, value = o.partition("=")
        if eq and key.strip() == "lot.devices":
            try:
                devices = int(value.strip())
            except ValueError:
                raise Fail(f"--set {o}: lot.devices: must be an integer", 2)
    if devices is None:
        devices = default_devices(gyro_sim)
    if not isinstance(devices, int) or isinstance(devices, bool) or devices < 1:
        raise Fail(f"{path}: lot.devices: must be an integer >= 1 (got {devices!r})", 2)
    return data, devices


def default_devices(gyro_sim):
    """[lot] devices of `gyro-sim lot --print-config` (the lot files' defaults)."""
    try:
        p = subprocess.run([gyro_sim, "lot", "--print-config"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           timeout=60)
        value = tomllib.loads(p.stdout.decode("utf-8", "replace"))["lot"]["devices"] if p.returncode == 0 else None
    except (OSError, subprocess.TimeoutExpired, tomllib.TOMLDecodeError, KeyError, TypeError) as e:
        raise Fail(f"{gyro_sim} lot --print-config: no default for lot.devices ({e})", 2)
    if value is None:
        raise Fail(f"{gyro_sim} lot --print-config: exit {p.returncode}", 2)
    return value


def batches(devices, batch):
    """[(first, count)] covering 0..devices-1 in order, `batch` devices each (the last fewer)."""
    return [(a, min(batch, devices - a)) for a in range(0, devices, batch)]


def auto_batch(devices, workers, device_s):
    """About DEFAULT_BATCH_S of work per task (device_s: the local check's time for one
    device, process start included), but at least ~4 tasks per worker thread."""
    by_time = max(1, min(1000, round(DEFAULT_BATCH_S / max(device_s, 1e-3))))
    by_balance = max(1, math.ceil(devices / (4 * max(1, workers))))
    return min(by_time, by_balance)


def split_address(addr):
    """(host, port) of tcp://HOST:PORT; Fail(2) when it is not one."""
    scheme, sep, rest = addr.partition("://") if "://" in addr else ("tcp", "://", addr)  # HOST:PORT is tcp
    if scheme not in ("tcp", "tls"):
        raise Fail(f"cannot reach the Dask scheduler at {addr}: not a tcp://HOST:PORT address", 2)
    host, sep, port = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit():
        raise Fail(f"cannot reach the Dask scheduler at {addr}: not a tcp://HOST:PORT address", 2)
    return host, int(port)


def probe(addr, timeout):
    """A plain TCP connect first, for a clear reason (refused, unknown host, timed out)."""
    host, port = split_address(addr)
    found = {}

    def resolve():  # in a thread: a resolver that does not answer must not hold us past the timeout
        try:
            found["infos"] = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        except (socket.gaierror, UnicodeError) as e:
            found["error"] = getattr(e, "strerror", None) or str(e)

    t = threading.Thread(target=resolve, daemon=True)
    t.start()
    t.join(timeout)
    if "infos" not in found:
        why = found.get("error", f"no answer from the resolver within {timeout:.0f} s")
        raise Fail(f"cannot reach the Dask scheduler at {addr}: cannot resolve host {host!r}: {why}", 2)
    infos = found["infos"]
    why = "no address"
    for family, kind, proto, _, sockaddr in infos:
        try:
            with socket.socket(family, kind, proto) as s:
                s.settimeout(timeout)
                s.connect(sockaddr)
                return
        except ConnectionRefusedError:
            why = f"connection refused (nothing listens on port {port})"
        except socket.timeout:
            why = f"no answer within {timeout:.0f} s"
        except OSError as e:
            why = e.strerror or str(e)
    raise Fail(f"cannot reach the Dask scheduler at {addr}: {why}", 2)


def quiet_dask_logs():
    """distributed's own log lines (a lost connection is logged with its traceback) off:
    this script says what went wrong in one line. GYRO_LOT_DASK_LOGS=1 keeps them."""
    import logging
    if os.environ.get("GYRO_LOT_DASK_LOGS"):
        return
    for name in ("distributed", "tornado", "asyncio"):
        logger = logging.getLogger(name)
        logger.setLevel(logging.CRITICAL + 1)
        for handler in logger.handlers:
            handler.setLevel(logging.CRITICAL + 1)
    for name in list(logging.root.manager.loggerDict):
        if name.startswith(("distributed.", "tornado.")):
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def cancel_quietly(client, futures):
    """Cancels what is left; never raises (the scheduler may be the thing that is gone)."""
    try:
        if client.status == "running":
            client.cancel(futures, asynchronous=False)
    except Exception:
        pass


def connect(addr, timeout):
    """A distributed.Client on addr within `timeout` seconds overall, or Fail(2)."""
    t0 = time.monotonic()
    probe(addr, min(5.0, timeout))
    from distributed import Client
    quiet_dask_logs()
    left = max(2.0, timeout - (time.monotonic() - t0))
    try:
        return Client(addr, timeout=left, set_as_default=False)
    except (OSError, ValueError, TimeoutError) as e:
        why = re.sub(r"after (\d+)\.\d+ s", r"after \1 s", str(e)) or type(e).__name__
        raise Fail(f"cannot reach the Dask scheduler at {addr}: {why}", 2)


def stderr_text(raw, keep=30):
    """gyro-sim's stderr without its progress lines (carriage-return updates), the last
    `keep` lines."""
    lines = raw.decode("utf-8", "replace").replace("\r", "\n").splitlines()
    lines = [l.rstrip() for l in lines if l.strip() and not re.search(r"devices/s, .* left\s*$", l)]
    return "\n".join(lines[-keep:])


def die_with_parent_fn():
    """A preexec_fn setting PR_SET_PDEATHSIG to SIGKILL (None where there is no prctl)."""
    import ctypes
    import signal
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up before the fork
    except (OSError, AttributeError):
        return None
    return lambda: prctl(1, int(signal.SIGKILL))


def gyro_rows(lot_text, lot_name, sets, gyro_sim, first, count, timeout):
    """gyro-sim for devices first..first+count-1 in a temporary directory, here.

    Returns (exit code, stderr text, devices.csv text or None); exit code None when it
    did not finish within `timeout` s. FileNotFoundError when there is no binary."""
    import shutil
    import subprocess as subprocess_
    import tempfile
    from pathlib import Path as Path_
    if not os.access(gyro_sim, os.X_OK):
        raise FileNotFoundError(f"gyro-sim not found or not executable at {gyro_sim}")

    # A killed worker takes its gyro-sim with it (Linux: PR_SET_PDEATHSIG): through
    # util-linux's setpriv where there is one (Python then spawns without a fork of the
    # whole worker: a preexec_fn cost the worker 0.06 CPU s a task), else a preexec_fn.
    setpriv = shutil.which("setpriv")
    prefix, preexec = ([setpriv, "--pdeathsig", "KILL"], None) if setpriv else ([], die_with_parent_fn())

    tmp = tempfile.mkdtemp(prefix=f"gyro-lot-{first}-")
    try:
        lot = Path_(tmp) / lot_name
        lot.write_bytes(lot_text)
        out = Path_(tmp) / "out"
        cmd = prefix + [gyro_sim, "lot", str(lot), "--first", str(first), "--count", str(count),
               "--rows-only", "--jobs", "1", "--out", str(out)] + [x for s in sets for x in ("--set", s)]
        try:
            p = subprocess_.run(cmd, stdout=subprocess_.DEVNULL, stderr=subprocess_.PIPE, timeout=timeout,
                                preexec_fn=preexec)
        except subprocess_.TimeoutExpired:
            return None, "", None
        err = stderr_text(p.stderr)
        try:
            text = (out / "devices.csv").read_text()
        except OSError:
            text = None
        return p.returncode, err, text
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_batch(lot_text, lot_name, sets, gyro_sim, first, count, timeout):
    """On a worker: the rows of devices first..first+count-1; returns (csv text, worker).

    Sent by value with gyro_rows (cloudpickle pickles __main__'s functions), so the
    workers need only python3-distributed and the gyro-sim binary, not this script."""
    import socket as socket_
    try:
        from distributed import get_worker
        w = get_worker()
        where = f"{w.name} {w.address} ({socket_.gethostname()})" if w.name != w.address else \
            f"{w.address} ({socket_.gethostname()})"
    except Exception:
        where = socket_.gethostname()
    try:
        rc, err, text = gyro_rows(lot_text, lot_name, sets, gyro_sim, first, count, timeout)
    except FileNotFoundError as e:
        raise RuntimeError(f"worker {where}: {e}: the workers need the binary at the same path "
                           "(a shared file system or the same install)")
    if rc is None:
        raise RuntimeError(f"worker {where}: gyro-sim did not finish within {timeout:.0f} s")
    if rc != 0:
        raise RuntimeError(f"worker {where}: gyro-sim exit {rc}" + (f"; its stderr:\n{err}" if err else " (no stderr)"))
    if text is None:
        raise RuntimeError(f"worker {where}: gyro-sim exit 0 but it wrote no devices.csv")
    return text, where


def check_rows(text, first, count):
    """(header, {index: row line}) of one batch; ValueError unless exactly first..first+count-1."""
    lines = text.splitlines()
    if not lines or not lines[0].startswith("index"):
        raise ValueError("no header line starting with 'index'")
    rows = {}
    for line in lines[1:]:
        if not line:
            continue
        key = line.split(",", 1)[0]
        if not key.isdigit():
            raise ValueError(f"a row whose index is not an integer: {line[:60]!r}")
        i = int(key)
        if i in rows:
            raise ValueError(f"index {i} twice")
        rows[i] = line
    want = set(range(first, first + count))
    if set(rows) != want:
        missing = sorted(want - set(rows))
        extra = sorted(set(rows) - want)
        raise ValueError(f"indices missing {missing[:10]}, unexpected {extra[:10]}")
    return lines[0], rows


def local_check(lot_text, lot_name, sets, gyro_sim, devices):
    """gyro-sim on the first devices here, before the cluster: bad input is exit 2 at once.
    Returns the seconds a device took, gyro-sim's start included (for the batch size)."""
    n = min(devices, CHECK_DEVICES)
    t0 = time.monotonic()
    try:
        rc, err, text = gyro_rows(lot_text, lot_name, sets, gyro_sim, 0, n, 300.0)
    except FileNotFoundError as e:
        raise Fail(str(e), 2)
    if rc == 2:  # gyro-sim's own "gyro-sim: error: ..." names what is wrong
        lines = [l for l in err.splitlines() if "error:" in l]
        raise Fail(lines[-1].split("error:", 1)[1].strip() if lines else f"gyro-sim exit 2: {err}", 2)
    if rc != 0 or text is None:
        raise Fail(f"gyro-sim on devices 0..{n - 1} here: exit {rc}" + (f"; its stderr:\n{err}" if err else ""), 1)
    try:
        check_rows(text, 0, n)
    except ValueError as e:
        raise Fail(f"gyro-sim's rows for devices 0..{n - 1}: {e}", 1)
    return (time.monotonic() - t0) / n


class Progress:
    """Batches done / total and devices/s on stderr, at most every `every` seconds."""

    def __init__(self, total_batches, devices, quiet, every=0.5):
        self.total, self.devices, self.every, self.quiet = total_batches, devices, every, quiet
        self.t0 = time.monotonic()
        self.last = -1e9

    def update(self, done, devices_done, final=False):
        now = time.monotonic()
        if self.quiet or (not final and now - self.last < self.every):
            return
        self.last = now
        dt = max(now - self.t0, 1e-9)
        print(f"lot-dask: batches {done}/{self.total}, devices {devices_done}/{self.devices}, "
              f"{devices_done / dt:.1f} devices/s, {dt:.1f} s", file=sys.stderr, flush=True)


def collect(client, futures, spans, devices, quiet):
    """Each batch's rows once, by its first index; Fail(1) on a failed or wrong batch."""
    from distributed import as_completed
    header, rows, by_worker = None, {}, {}
    done = set()
    progress = Progress(len(futures), devices, quiet)
    for fut in as_completed(futures, loop=client.loop):
        first, count = spans[fut.key]
        if first in done:  # the same batch twice (cannot happen with stable keys; keep once)
            continue
        if fut.status != "finished":
            why = "cancelled"
            if client.status != "running":
                raise Fail(f"lost the connection to the Dask scheduler at {client.scheduler.address} after "
                           f"{len(done)} of {len(futures)} batches", 1)
            if fut.status == "error":
                exc = fut.exception()
                why = f"{type(exc).__name__}: {exc}"
            cancel_quietly(client, futures)
            raise Fail(f"batch first={first} count={count} (devices {first}..{first + count - 1}) failed: {why}", 1)
        text, where = fut.result()
        try:
            h, r = check_rows(text, first, count)
        except ValueError as e:
            cancel_quietly(client, futures)
            raise Fail(f"batch first={first} count={count}: wrong rows from {where}: {e}", 1)
        if header is not None and h != header:
            cancel_quietly(client, futures)
            raise Fail(f"batch first={first}: its header differs from the other batches'", 1)
        header = h
        twice = sorted(set(r) & set(rows))
        if twice:  # disjoint batches make this impossible; a device is never counted twice
            cancel_quietly(client, futures)
            raise Fail(f"batch first={first}: devices {twice[:10]} already came from another batch", 1)
        rows.update(r)
        done.add(first)
        by_worker[where] = by_worker.get(where, 0) + 1
        fut.release()
        progress.update(len(done), len(rows), final=len(done) == len(futures))
    return header, rows, by_worker


def verify_all(rows, devices):
    """Every index 0..devices-1 exactly once (rows is a dict: no index twice); else Fail(1)."""
    missing = [i for i in range(devices) if i not in rows]
    extra = sorted(i for i in rows if not 0 <= i < devices)
    if missing or extra:
        raise Fail(f"after the run: devices missing {missing[:20]}, unexpected {extra[:20]}", 1)


def write_rows(out, header, rows):
    out.mkdir(parents=True, exist_ok=True)
    path = out / "devices.csv"
    tmp = out / "devices.csv.part"
    with open(tmp, "w", newline="") as f:
        f.write(header + "\n")
        for i in sorted(rows):
            f.write(rows[i] + "\n")
    os.replace(tmp, path)
    return path


def summarize(gyro_sim, lot, sets, rows_path, out):
    cmd = [gyro_sim, "lot-summary", str(lot), "--rows", str(rows_path), "--out", str(out)] + \
        [x for s in sets for x in ("--set", s)]
    try:
        p = subprocess.run(cmd, timeout=600)
    except subprocess.TimeoutExpired:
        raise Fail("gyro-sim lot-summary did not finish within 600 s", 1)
    if p.returncode != 0:
        raise Fail(f"gyro-sim lot-summary exit {p.returncode}", 1)


def note(a, text):
    if not a.quiet:
        print(text, file=sys.stderr, flush=True)


def run(a):
    lot = Path(a.lot).resolve()
    gyro_sim = a.gyro_sim
    if not os.path.isabs(gyro_sim):
        raise Fail(f"--gyro-sim {gyro_sim}: must be an absolute path (the workers run it at that path)", 2)
    if a.batch < 0:
        raise Fail(f"--batch {a.batch}: must be >= 1 (or 0: automatic)", 2)
    lot_text, devices = read_lot(lot, gyro_sim, a.sets)
    device_s = local_check(lot_text, lot.name, a.sets, gyro_sim, devices)
    client = connect(a.scheduler, a.connect_timeout)
    try:
        workers = len(client.scheduler_info().get("workers", {}))
        batch = a.batch or auto_batch(devices, workers, device_s)
        spans_list = batches(devices, batch)
        digest = hashlib.sha256(b"\0".join([lot_text, gyro_sim.encode()] + [x.encode() for x in a.sets])).hexdigest()[:16]
        note(a, f"lot-dask: {devices} devices in {len(spans_list)} batches of {batch} on {a.scheduler} "
                f"({workers} workers now; {device_s:.3f} s a device here)")
        if workers == 0:
            note(a, "lot-dask: no worker has joined the scheduler yet: the batches wait for one")
        t0 = time.monotonic()
        futures, spans = [], {}
        for first, count in spans_list:
            key = f"gyro-lot-{digest}-{first}-{count}"
            fut = client.submit(run_batch, lot_text, lot.name, a.sets, gyro_sim, first, count, a.batch_timeout,
                                key=key, retries=0)
            futures.append(fut)
            spans[fut.key] = (first, count)
        header, rows, by_worker = collect(client, futures, spans, devices, a.quiet)
        wall = time.monotonic() - t0
    finally:
        try:
            client.close(timeout=10)
        except Exception:
            pass
    verify_all(rows, devices)
    out = Path(a.out)
    rows_path = write_rows(out, header, rows)
    shares = ", ".join(f"{w} {n}" for w, n in sorted(by_worker.items()))
    note(a, f"lot-dask: {devices} devices in {wall:.2f} s ({devices / wall:.1f} devices/s); "
         f"batches by worker: {shares}")
    summarize(gyro_sim, a.lot, a.sets, rows_path, out)  # the path as given: summary.json names it
    add_run_block(out / "summary.json", {
        "engine": "dask", "scheduler": a.scheduler, "workers_at_start": workers,
        "batches_by_worker": by_worker, "batch": batch, "batches": len(spans_list),
        "wall_s": wall, "devices_per_s": devices / wall})
    return 0


def add_run_block(path, run_info):
    """summary.json's "run" block, as the embedded run has one (its engine, the time)."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise Fail(f"{path}: gyro-sim lot-summary wrote no readable summary ({e})", 1)
    summary["run"] = run_info
    tmp = path.with_suffix(".json.part")
    tmp.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def main(argv):
    a = parse_args(argv)
    try:
        return run(a)
    except Fail as e:
        print(f"{PROG}: error: {e}", file=sys.stderr, flush=True)
        return e.rc
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
