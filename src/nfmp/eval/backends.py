"""Where the independent units of a benchmark or a sweep run: worker processes on this machine, or Ray tasks.

A :class:`Unit` is one fit-and-score (one method, one seed, one config): a module-level function that reads its
input folders (datasets) and writes one output folder (the run folder with its ``evaluation.json``).
:func:`run_units` runs a list of them on a :class:`Backend`:

- ``local``: a pool of ``jobs`` spawned worker processes of this machine, reading and writing the folders in place;
- ``ray``: one Ray task per unit (``pip install nfmp[cluster]``), on a Ray instance this process starts (``jobs``
  CPUs) or on an existing cluster (``address``). Nothing needs a shared filesystem: every input folder is read once
  here, put once in Ray's object store and written into a scratch folder on the node that runs the task; the task
  sends its output folder's files back and this process writes them into place (first beside it, then renamed, so
  an interrupted transfer leaves no half-written run) as soon as that unit finishes.

A unit computes the same on either backend given the same torch thread count (``threads``), so both give identical
numbers for the same seeds.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from nfmp.errors import ConfigError, NfmpError

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Backend:
    """How to run independent units.

    Attributes:
        kind: ``local`` (worker processes here) or ``ray`` (Ray tasks).
        jobs: units at once; ``None``: 1 for ``local``, every CPU of this machine for a Ray instance started here,
            as many as the cluster schedules for an existing Ray cluster.
        address: the Ray cluster to use (``ray://host:10001``, ``host:6379`` or ``auto``); ``None`` starts a local
            Ray instance for the run and stops it afterwards (``ray`` only).
        threads: torch threads per unit (and the CPUs each Ray task asks for); ``None``: ``cpu_count // jobs``
            for parallel local workers, 1 for Ray.
    """

    kind: str = "local"
    jobs: int | None = None
    address: str | None = None
    threads: int | None = None

    def validate(self) -> None:
        """Raise :class:`ConfigError` for an unknown kind, a non-positive ``jobs`` or ``threads``, or an address
        without Ray."""
        if self.kind not in BACKENDS:
            raise ConfigError(f"unknown backend {self.kind!r}; choose one of {', '.join(BACKENDS)}")
        for name in ("jobs", "threads"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ConfigError(f"{name} must be >= 1, got {value}")
        if self.address is not None and self.kind != "ray":
            raise ConfigError("--address names a Ray cluster; use it with --backend ray")

    @property
    def in_process(self) -> bool:
        """Whether the units run one after another in this process (local, one job), where progress bars show."""
        return self.kind == "local" and (self.jobs or 1) == 1

    def unit_threads(self) -> int:
        """The torch threads of one unit."""
        if self.threads is not None:
            return self.threads
        if self.kind == "ray":
            return 1
        jobs = self.jobs or 1
        return max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else torch.get_num_threads()

    def local_ray_cpus(self) -> int:
        """The CPUs of a Ray instance started here: ``jobs`` (default: every CPU) units of ``threads``."""
        return (self.jobs or os.cpu_count() or 1) * self.unit_threads()

    def to_dict(self) -> dict:
        """JSON form for results files: ``kind``, ``jobs``, ``address``, ``threads`` (resolved) and ``words``."""
        jobs = self.jobs or (1 if self.kind == "local" else None)
        return {"kind": self.kind, "jobs": jobs, "address": self.address, "threads": self.unit_threads(), "words": self.words()}

    def words(self) -> str:
        """How the units ran, in words (for table captions)."""
        threads = f"{self.unit_threads()} torch thread(s) each"
        if self.kind == "ray":
            where = f"the Ray cluster at {self.address}" if self.address else f"a local Ray instance of {self.local_ray_cpus()} CPUs"
            limit = f", at most {self.jobs} at once" if self.address and self.jobs else ""
            return f"runs as Ray tasks on {where}{limit}, {threads}"
        if self.in_process:
            return f"runs one after another in one process, {self.unit_threads()} torch thread(s)"
        return f"runs in {self.jobs} parallel worker processes of {threads}"


@dataclass(frozen=True)
class Unit:
    """One independent piece of work: ``function(inputs, output, *args)``.

    Attributes:
        function: a module-level function (workers import it by name) that reads the folders ``inputs`` (name ->
            folder) and writes the folder ``output``; it returns nothing.
        args: its further arguments (picklable).
        inputs: name -> input folder on this machine.
        output: the folder the unit writes on this machine; one that exists already is passed to the unit as it
            is (a finished fit in it is reused).
        label: what the unit is, for progress lines.
    """

    function: Callable[..., None]
    args: tuple
    inputs: dict[str, Path]
    output: Path
    label: str


def run_units(units: list[Unit], backend: Backend, progress: bool = True) -> None:
    """Run every unit on ``backend``, in order of submission; the first failure is raised after the units already
    finished are written."""
    backend.validate()
    if not units:
        return
    if backend.kind == "ray":
        _run_on_ray(units, backend, progress)
    elif backend.in_process:
        _run_here(units, backend.unit_threads())
    else:
        _run_in_processes(units, backend)


def _run_here(units: list[Unit], threads: int) -> None:
    """One after another in this process, with ``threads`` torch threads (restored afterwards)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for unit in units:
            unit.function(unit.inputs, unit.output, *unit.args)
    finally:
        torch.set_num_threads(before)


def _run_in_processes(units: list[Unit], backend: Backend) -> None:
    """``jobs`` spawned worker processes with ``threads`` torch threads each, reading and writing in place."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    threads = backend.unit_threads()
    context = get_context("spawn")
    with ProcessPoolExecutor(max_workers=backend.jobs or 1, mp_context=context, initializer=torch.set_num_threads, initargs=(threads,)) as pool:
        futures = [pool.submit(unit.function, unit.inputs, unit.output, *unit.args) for unit in units]
        for future in futures:
            future.result()


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs Ray: pip install 'nfmp[cluster]'") from None
    return ray


def _run_on_ray(units: list[Unit], backend: Backend, progress: bool) -> None:
    """One Ray task per unit, its inputs shipped through the object store and its output folder sent back."""
    ray = _import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        if backend.address is None:
            ray.init(num_cpus=backend.local_ray_cpus(), include_dashboard=False, log_to_driver=progress)
        else:
            ray.init(address=backend.address, log_to_driver=progress)
    try:
        threads = backend.unit_threads()
        task = ray.remote(_ray_unit).options(num_cpus=threads)
        shipped: dict[Path, object] = {}
        for unit in units:  # every input folder once, however many units read it
            for folder in unit.inputs.values():
                if folder not in shipped:
                    shipped[folder] = ray.put(_pack(folder))
        limit = backend.jobs if backend.address else None
        waiting = list(range(len(units)))
        running: dict[object, int] = {}
        finished = 0
        while waiting or running:
            while waiting and (limit is None or len(running) < limit):
                index = waiting.pop(0)
                unit = units[index]
                names = list(unit.inputs)
                previous = _pack(unit.output) if unit.output.is_dir() else None
                running[task.remote(unit.function, unit.args, names, threads, previous, *[shipped[unit.inputs[n]] for n in names])] = index
            [done], _ = ray.wait(list(running), num_returns=1)
            unit = units[running.pop(done)]
            try:
                files, seconds = ray.get(done)
            except ray.exceptions.RayTaskError as err:
                for ref in running:
                    ray.cancel(ref, force=True)
                cause = getattr(err, "cause", None)
                print(f"{unit.label}: failed on Ray", file=sys.stderr)
                raise (cause if isinstance(cause, NfmpError) else err) from None
            _unpack_into(files, unit.output)
            finished += 1
            if progress:
                print(f"[{finished}/{len(units)}] {unit.label}: done in {seconds:.0f} s on Ray", flush=True)
    finally:
        if started_here:
            ray.shutdown()


def _ray_unit(function: Callable[..., None], args: tuple, names: list[str], threads: int, previous: dict | None, *inputs: dict) -> tuple[dict[str, bytes], float]:
    """The body of a Ray task: write the shipped folders into a scratch folder, run the unit there, and return its
    output folder's files (relative path -> bytes) and its seconds."""
    torch.set_num_threads(threads)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nfmp-unit-") as scratch:
        root = Path(scratch)
        folders = {name: _unpack(files, root / "inputs" / name) for name, files in zip(names, inputs)}
        output = root / "output"
        if previous is not None:
            _unpack(previous, output)
        function(folders, output, *args)
        return _pack(output), time.perf_counter() - started


def _pack(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``: relative POSIX path -> content."""
    return {path.relative_to(folder).as_posix(): path.read_bytes() for path in sorted(Path(folder).rglob("*")) if path.is_file()}


def _unpack(files: dict[str, bytes], folder: Path) -> Path:
    """Write :func:`_pack` output under ``folder`` (created) and return it."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
    return folder


def _unpack_into(files: dict[str, bytes], folder: Path) -> None:
    """Replace ``folder`` by the files of a finished unit: written beside it first, then renamed into place."""
    partial = folder.with_name(folder.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    _unpack(files, partial)
    if folder.exists():
        shutil.rmtree(folder)
    partial.rename(folder)
