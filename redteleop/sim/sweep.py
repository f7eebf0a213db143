"""Sweeps: many runs of one scenario over a grid and Monte-Carlo samples, on every core
(a ``dask.distributed`` LocalCluster) or on an existing Dask cluster, into one table.

A sweep spec (TOML or a dict)::

    scenario = "free-motion"        # a shipped name or a path
    duration = 10.0                 # optional overrides of the scenario's own keys
    [grid]                          # cartesian product, keys are dotted scenario paths
    "gains.Ks" = [30.0, 50.0, 70.0]
    [random]                        # optional Monte-Carlo block, crossed with the grid
    samples = 20
    seed = 0
    "operator.stiffness" = { uniform = [100.0, 400.0] }

Run ``i`` is grid point ``i // samples`` with sample ``i % samples``; sample ``s`` draws
the same random values at every grid point (common random numbers: differences between
grid points are not sampling noise). Each run's seed is drawn from
``SeedSequence(seed, spawn_key=(1, i))`` and set as the run's scenario key ``seed``, so
``redteleop run SCENARIO --set KEY=VALUE ... --set seed=SEED`` (:func:`run_command`)
reproduces a row alone, bit for bit.

Results go to ``--out`` as they arrive: a folder of Parquet parts (one per finished
batch) plus ``_manifest.json`` recording the spec; a rerun with the same ``--out`` runs
only the missing rows, and an ``--out`` that records another spec is refused.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import shlex
import sys
import time
import tomllib
import traceback
import uuid
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..analysis.metrics import summary
from ..errors import DivergenceError, RedteleopError, ScenarioError, SweepError
from . import scenario as scn
from .schema import _number

#: Sweep-spec keys that are not scenario keys.
SPEC_KEYS = ("scenario", "grid", "random")
#: Columns every row has besides its parameters and metrics, in table order.
ROW_COLUMNS = ("run", "seed", "status", "message", "wall_time", "cpu_time", "t_end", "worker")
STATUSES = ("ok", "diverged", "error")
MANIFEST = "_manifest.json"
#: Bump when the meaning of a row changes: an --out written by another layout is refused.
LAYOUT_VERSION = 1


# -- the spec -----------------------------------------------------------------------------

class Uniform(NamedTuple):
    """``{ uniform = [low, high] }``: uniform on [low, high)."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class Normal(NamedTuple):
    """``{ normal = [mu, sigma] }``: Gaussian of mean mu, standard deviation sigma."""

    mu: float
    sigma: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.normal(self.mu, self.sigma))


DISTRIBUTIONS = {"uniform": Uniform, "normal": Normal}


class Run(NamedTuple):
    """One run of a sweep: its index, seed and parameters (dotted key -> value)."""

    index: int  # type: ignore[assignment]  # the run's number (the tuple's index() is unused)
    seed: int
    params: dict


class SweepSpec(NamedTuple):
    """A checked sweep spec. ``base``: the scenario with the spec's overrides applied;
    ``overrides``: those overrides as dotted keys (part of every row's command)."""

    scenario: str
    base: dict
    overrides: dict
    grid: dict
    random: dict
    samples: int
    seed: int
    raw: dict

    @property
    def params(self) -> list[str]:
        """The parameter columns, in table order: grid keys, then random keys."""
        return [*self.grid, *self.random]

    def __len__(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * self.samples

    def runs(self) -> list[Run]:
        """Every run, in index order (deterministic: the same spec gives the same list)."""
        draws = []
        for s in range(self.samples):
            rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(0, s)))
            draws.append({key: dist.draw(rng) for key, dist in self.random.items()})
        out = []
        for g, point in enumerate(itertools.product(*self.grid.values())):
            for s in range(self.samples):
                i = g * self.samples + s
                seed = int(np.random.SeedSequence(self.seed, spawn_key=(1, i)).generate_state(1)[0])
                out.append(Run(i, seed, {**dict(zip(self.grid, point)), **draws[s]}))
        return out

    def settings(self, run: Run) -> dict:
        """Every scenario setting of ``run`` beyond the scenario file: overrides, parameters
        and the seed (what ``redteleop run --set`` needs to reproduce it)."""
        return {**self.overrides, **run.params, "seed": run.seed}

    def fingerprint(self) -> dict:
        """What an ``--out`` records: a rerun must match it to resume."""
        return {"layout": LAYOUT_VERSION, "spec": self.raw, "scenario": self.base}


def _flatten(raw: dict) -> dict:
    """Top-level overrides as dotted keys: ``duration = 10`` and ``[gains] Ks = 50``."""
    out = {}
    for key, value in raw.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                out[f"{key}.{sub}"] = v
        else:
            out[key] = value
    return out


def _check_param_key(key: str, where: str) -> None:
    if key == "seed":
        raise SweepError(f"sweep spec {where} 'seed': each run's seed is derived from [random] seed and "
                         "the run index; it is not a parameter")


def load_spec(spec) -> SweepSpec:
    """A sweep spec from a TOML path, a dict or a SweepSpec, checked: every key against
    the scenario schema and every run's scenario validated before anything runs (a
    ScenarioError naming the key and the run)."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, (str, Path)):
        path = Path(spec)
        if not path.is_file():
            raise SweepError(f"sweep spec not found: {path}")
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as err:
            raise SweepError(f"{path}: cannot read the sweep spec: {err}") from err
        # a scenario path is relative to the spec's folder, like an include
        ref = raw.get("scenario")
        if isinstance(ref, str) and ref.endswith(".toml") and not Path(ref).is_absolute():
            raw["scenario"] = str((path.parent / ref).resolve())
    elif isinstance(spec, dict):
        raw = json.loads(json.dumps(spec))  # a plain copy; refuses what JSON cannot record
    else:
        raise SweepError(f"a sweep spec is a TOML path or a dict, got {type(spec).__name__}")
    if not isinstance(raw.get("scenario"), str):
        raise SweepError("sweep spec: 'scenario' (a shipped scenario name or a .toml path) is required")
    grid = raw.get("grid", {})
    random = dict(raw.get("random", {}))
    if not isinstance(grid, dict) or not isinstance(random, dict):
        raise SweepError("sweep spec: [grid] and [random] are tables")
    base_scenario = scn.load_scenario(raw["scenario"])
    overrides = _flatten({k: v for k, v in raw.items() if k not in SPEC_KEYS})
    base = scn.apply_settings(base_scenario, overrides)

    for key, values in grid.items():
        _check_param_key(key, "[grid]")
        if not isinstance(values, list) or not values:
            raise SweepError(f"sweep spec [grid] {key!r}: expected a non-empty list of values, got {values!r}")
    samples = random.pop("samples", 1)
    seed = random.pop("seed", base.get("seed", 0))
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise SweepError(f"sweep spec [random] samples: expected a positive integer, got {samples!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(f"sweep spec [random] seed: expected an integer >= 0, got {seed!r}")
    dists = {}
    for key, value in random.items():
        _check_param_key(key, "[random]")
        if key in grid:
            raise SweepError(f"sweep spec: {key!r} is in both [grid] and [random]")
        kind = next(iter(value), None) if isinstance(value, dict) and len(value) == 1 else None
        args = value.get(kind) if kind else None
        if kind not in DISTRIBUTIONS or not (isinstance(args, list) and len(args) == 2
                                             and all(_number(a) for a in args)):
            raise SweepError(f"sweep spec [random] {key!r}: expected {{ uniform = [low, high] }} or "
                             f"{{ normal = [mu, sigma] }}, got {value!r}")
        if (kind == "uniform" and not args[0] < args[1]) or (kind == "normal" and not args[1] > 0):
            raise SweepError(f"sweep spec [random] {key!r}: expected low < high (uniform) or sigma > 0 "
                             f"(normal), got {kind} = {args}")
        dists[key] = DISTRIBUTIONS[kind](*map(float, args))
    out = SweepSpec(raw["scenario"], base, overrides, grid, dists, samples, seed, raw)
    for run in out.runs():  # every key and value, before any run starts
        try:
            scn.apply_settings(base, {**run.params, "seed": run.seed})
        except ScenarioError as err:
            shown = ", ".join(f"{k}={v!r}" for k, v in run.params.items())
            raise ScenarioError(f"sweep run {run.index} ({shown}): {err}") from None
    return out


def run_command(spec, row) -> str:
    """The ``redteleop run`` command that reproduces ``row`` (a Run, a dict or a DataFrame
    row of this spec's results) alone."""
    spec = load_spec(spec)
    if not isinstance(row, Run):
        row = Run(int(row["run"]), int(row["seed"]), {k: _plain(row[k]) for k in spec.params})
    args = ["redteleop", "run", spec.scenario]
    for key, value in spec.settings(row).items():
        args += ["--set", f"{key}={_toml(value)}"]
    return shlex.join(args)


def _plain(value):
    """numpy scalars and arrays (from a DataFrame) as Python values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value.item() if isinstance(value, np.generic) else value


def _toml(value) -> str:
    """A value as ``parse_setting`` reads it back exactly (repr of a float round-trips)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


# -- one run (on a worker) ----------------------------------------------------------------

def run_one(base: dict, run: Run) -> dict:
    """Run ``run`` of a sweep and return its row. Never raises: a run that diverges or
    fails is a row with its status and message (metrics of the partial log, if any)."""
    start, cpu = time.perf_counter(), time.process_time()
    row: dict[str, Any] = {"run": run.index, **run.params, "seed": run.seed, "status": "ok", "message": "",
                           "t_end": math.nan, "worker": f"{os.uname().nodename}:{os.getpid()}"}
    log = tele = None
    try:
        setup = scn.build(scn.apply_settings(base, {**run.params, "seed": run.seed}))
        tele = setup.tele
        log = scn.run(setup, progress=False)
    except Exception as err:  # noqa: BLE001 - every failure is a row, never a failed sweep
        row["status"] = "diverged" if isinstance(err, DivergenceError) else "error"
        row["message"] = f"{type(err).__name__}: {err}" if isinstance(err, RedteleopError) else \
            "".join(traceback.format_exception_only(err)).strip()
        log = getattr(err, "log", None)
    if log is not None and tele is not None and log.steps >= 1:
        row["t_end"] = float(log["t"][-1])
        try:
            row.update(summary(log, tele))
        except Exception as err:  # noqa: BLE001 - a partial log the metrics cannot read
            if row["status"] == "ok":
                row["status"] = "error"
            row["message"] = (row["message"] + "; " if row["message"] else "") + f"metrics: {err}"
    # cpu_time < wall_time: the worker waited for a core (a machine busier than its workers)
    row["wall_time"], row["cpu_time"] = time.perf_counter() - start, time.process_time() - cpu
    return row


def warm_up_row(base: dict) -> dict:
    """One row of ``base`` off the sweep's count (the workers' warm-up, ``WarmUp``)."""
    return run_one(base, Run(-1, 0, {}))


# -- the results folder -------------------------------------------------------------------

class Store:
    """``--out``: a folder of Parquet parts plus ``_manifest.json`` with the spec.
    Parts are written whole (a temporary name, then renamed), so a killed sweep leaves
    only complete parts."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def open(self, spec: SweepSpec) -> None:
        """Create the folder, or check that it records ``spec``."""
        manifest = self.path / MANIFEST
        fingerprint = json.loads(json.dumps(spec.fingerprint()))
        if self.path.exists():
            if not manifest.is_file():
                if self.path.is_dir() and not any(self.path.iterdir()):
                    return self._write_manifest(fingerprint)
                raise SweepError(f"--out {self.path} exists and is not a sweep's results folder (no {MANIFEST})")
            try:
                recorded = json.loads(manifest.read_text())
            except (OSError, ValueError) as err:
                raise SweepError(f"--out {self.path}: cannot read {MANIFEST}: {err}") from err
            if recorded.get("fingerprint") != fingerprint:
                what = _first_difference(recorded.get("fingerprint"), fingerprint)
                raise SweepError(f"--out {self.path} holds the results of a different sweep ({what} differs); "
                                 "give another --out, or delete it to start over")
            return None
        self.path.mkdir(parents=True)
        return self._write_manifest(fingerprint)

    def _write_manifest(self, fingerprint: dict) -> None:
        _atomic_write(self.path / MANIFEST, json.dumps({"fingerprint": fingerprint}, indent=1).encode())

    def parts(self) -> list[Path]:
        return sorted(self.path.glob("part-*.parquet"))

    def load(self):
        """Every row written so far (one DataFrame; empty without parts)."""
        import pandas as pd

        frames = [pd.read_parquet(p) for p in self.parts()]
        if not frames:
            return pd.DataFrame(columns=list(ROW_COLUMNS))
        return pd.concat(frames, ignore_index=True)

    def done(self) -> set[int]:
        """Run indices already written."""
        import pyarrow.parquet as pq

        return {int(i) for p in self.parts() for i in pq.read_table(p, columns=["run"]).column("run").to_pylist()}

    def write(self, rows: list[dict], columns: list[str]) -> Path:
        """One part with ``rows`` (columns: ``columns`` first, then every other key in the
        order the rows give them; a key a row lacks is null there)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        n = len(self.parts())
        while (path := self.path / f"part-{n:06d}.parquet").exists():
            n += 1
        keys = [c for c in columns if any(c in r for r in rows)]
        keys += [k for k in dict.fromkeys(k for r in rows for k in r) if k not in keys]
        table = pa.table({k: [r.get(k) for r in rows] for k in keys})
        tmp = path.with_name(f".{path.name}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        return path


def load_results(out: str | Path):
    """The rows a sweep wrote to ``out`` so far, sorted by run index. (``pandas.read_parquet``
    on the folder takes its columns from the first part only: a part written by a batch
    of failed runs has no metric columns, and their values in later parts would be lost.)"""
    store = Store(out)
    if not (store.path / MANIFEST).is_file():
        raise SweepError(f"{store.path} is not a sweep's results folder (no {MANIFEST})")
    return store.load().sort_values("run", kind="stable").reset_index(drop=True)


def _first_difference(a, b, where: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                return _first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
    return where or "the spec"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _frame(df, columns: list[str]):
    """Rows in table order: run, parameters, seed, status, ..., then the metrics."""
    head = [c for c in columns if c in df.columns]
    df = df[head + [c for c in df.columns if c not in head]]
    for key in ("message", "worker", "status"):
        if key in df.columns:
            df[key] = df[key].astype(str)
    return df


# -- the sweep ----------------------------------------------------------------------------

class _Progress:
    """tqdm bar: runs done / failed / remaining, with tqdm's ETA."""

    def __init__(self, total: int, already: int, enabled: bool):
        self.failed = 0
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=already, unit="run", desc="sweep", file=sys.stderr)
        self.total, self.done = total, already

    def update(self, rows: list[dict]) -> None:
        self.done += len(rows)
        self.failed += sum(r["status"] != "ok" for r in rows)
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, remaining=self.total - self.done, refresh=False)
            self.bar.update(len(rows))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def worker_count(workers: int | None) -> int:
    """The number of local workers: ``workers``, checked, or one per core."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SweepError(f"workers: expected a positive integer, got {workers!r}")
    return workers or os.cpu_count() or 1


def local_cluster(workers: int | None = None):
    """A LocalCluster of ``workers`` (default: one per core) single-threaded worker
    processes; a worker that dies takes its task with it, and the scheduler retries that
    task once elsewhere (``allowed-failures = 1``) before reporting it."""
    import logging

    import dask
    from dask.distributed import LocalCluster

    n = worker_count(workers)
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        # CRITICAL: a run's failure is its row, a dead worker's task is retried; what dask
        # would log besides is shutdown noise (a worker's heartbeat to a scheduler that an
        # interrupt has just closed), printed as tracebacks
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0",
                            silence_logs=logging.CRITICAL)


def sweep(spec: Any, client: Any = None, out: str | Path | None = None, *, workers: int | None = None,
          progress: bool | None = None) -> Any:
    """Run a sweep; return one row per run (a pandas DataFrame, sorted by run index).

    ``client``: a ``dask.distributed.Client`` (or a scheduler address, ``tcp://host:8786``)
    to run on an existing cluster; without it a LocalCluster of ``workers`` processes
    (default one per core) is started and closed. ``out``: the results folder, written as
    runs finish; with an ``out`` that already holds some rows of this spec only the
    missing runs run. An interrupt (Ctrl-C) keeps every finished row in ``out`` and is
    raised again. From a script, call it under ``if __name__ == "__main__":``: the local
    workers are spawned processes that import the main module."""
    from dask.distributed import Client, as_completed

    spec = load_spec(spec)
    if client is None:
        worker_count(workers)
    store = Store(out) if out is not None else None
    if store is not None:
        store.open(spec)
    done = store.done() if store is not None else set()
    todo = [r for r in spec.runs() if r.index not in done]
    columns = ["run", *spec.params, *ROW_COLUMNS[1:]]
    rows: list[dict] = []
    bar = _Progress(len(spec), len(spec) - len(todo),
                    sys.stderr.isatty() if progress is None else progress)
    own_cluster = own_client = None
    futures: list = []
    try:
        if todo:
            if client is None:
                own_cluster = local_cluster(workers)
                client = own_client = Client(own_cluster)
            elif isinstance(client, str):
                try:
                    client = own_client = Client(client, timeout="30s")
                except (OSError, ValueError) as err:
                    raise SweepError(f"cannot reach the Dask scheduler at {client}: {err}") from None
            from ._warmup import WarmUp

            try:
                client.register_plugin(WarmUp(spec.base, warm_up_row), name=WarmUp.name)
            except Exception as err:  # noqa: BLE001 - the workers cannot even unpickle the plugin
                raise SweepError(f"the cluster's workers cannot set up redteleop ({type(err).__name__}: {err}); "
                                 "redteleop and its dependencies must be installed where the workers run") from err
            # keys unique to this call: the cluster must never hand back another sweep's run
            prefix = f"redteleop-run-{uuid.uuid4().hex[:12]}"
            futures = [client.submit(run_one, spec.base, r, key=f"{prefix}-{r.index}", pure=False) for r in todo]
            by_key = {f.key: r for f, r in zip(futures, todo)}
            for batch in as_completed(futures, with_results=False).batches():
                got = [_result(f, by_key[f.key]) for f in batch]
                if store is not None:
                    store.write(got, columns)
                rows += got
                bar.update(got)
    finally:
        bar.close()
        if futures and own_cluster is None and len(rows) < len(futures):
            with contextlib.suppress(Exception):  # an interrupt: free the user's cluster, if it still answers
                client.cancel([f for f in futures if not f.done()])
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
    import pandas as pd

    if store is not None:
        table = store.load()
    else:
        table = pd.DataFrame(rows) if rows else pd.DataFrame(columns=columns)
    return _frame(table, columns).sort_values("run", kind="stable").reset_index(drop=True)


def _result(future, run: Run) -> dict:
    """The row of a finished future; a task the cluster could not finish (its worker
    died on every try) is an ``error`` row naming why."""
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - KilledWorker, a lost node, a cancelled task
        return {"run": run.index, **run.params, "seed": run.seed, "status": "error",
                "message": f"{type(err).__name__}: {err}", "wall_time": math.nan, "cpu_time": math.nan, "t_end": math.nan,
                "worker": ""}
    finally:
        future.release()
