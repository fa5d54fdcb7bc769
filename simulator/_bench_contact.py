"""Contact evaluation cost per body and call on a winder scene (``--out DIR``).

Runs a scene (``--scene``, default ``data_samples/scenes/paper_reversing_quick.toml``;
``--t-end`` to cut it short) once untimed (numba compilation and caches) and
once with a timer around every ``ContactBody`` method the model and the driver
call: ``add_force`` (model force), ``add_jacobians``, ``power`` (driver, every
accepted step and output instant) and ``record`` (output instants), and one
around the model's ``force`` and ``jacobians``. The wall time of the timed run
includes the timers (about 1 us per call).

It uses only the component contract, so the same file measures an older tree
side by side: run it as a script with that tree first on ``PYTHONPATH``::

    OMP_NUM_THREADS=1 PYTHONPATH=/tmp/old python simulator/_bench_contact.py --out DIR ...

``--numpy`` evaluates every contact body by its NumPy reference path (this
tree only).

Output: ``DIR/contact_cost.csv`` (``component, method, calls, us_per_call,
total_s``) and ``DIR/contact_cost.json`` (the same plus scene, wall time,
steps, load average and the simulator package used).
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

__all__ = ["configure", "run"]

_QUICK = Path(__file__).resolve().parent.parent / "data_samples" / "scenes" / "paper_reversing_quick.toml"
_METHODS = ("add_force", "add_jacobians", "power", "record")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--scene", default=str(_QUICK), help="a winder scene (TOML)")
    parser.add_argument("--t-end", type=float, default=None, help="simulate only up to this time [s]")
    parser.add_argument("--numpy", action="store_true", help="NumPy reference path for every contact body")


def _timed(cls, name: str, acc: dict, label):
    """A wrapper of ``cls.name`` adding (calls, seconds) into ``acc[(label(self), name)]``."""
    inner = getattr(cls, name)

    def wrapper(self, *args):
        t0 = time.perf_counter()
        try:
            return inner(self, *args)
        finally:
            entry = acc[(label(self), name)]
            entry[0] += 1
            entry[1] += time.perf_counter() - t0
    return inner, wrapper


def _simulate(path: str, t_end: float | None):
    from filwind._schema import load_toml
    from simulator._scene import parse_scene, simulate_scene

    raw = load_toml(path)
    if t_end is not None:
        raw["scene"]["t_end_s"] = float(t_end)
    return simulate_scene(parse_scene(raw, file=path))


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    import simulator
    from filwind._io import write_json, write_table
    from simulator._bodies import ContactBody
    from simulator._model import FilamentModel

    if args.numpy:
        ContactBody.compiled = False
    _simulate(args.scene, 2e-5)              # compile and warm the caches
    acc: dict = collections.defaultdict(lambda: [0, 0.0])
    patches = [(ContactBody, m, lambda c: type(c).__name__ + ":" + "/".join(c.labels[:1])) for m in _METHODS]
    patches += [(FilamentModel, m, lambda c: "model") for m in ("force", "jacobians")]
    saved = []
    for cls, name, label in patches:
        inner, wrapper = _timed(cls, name, acc, label)
        saved.append((cls, name, inner))
        setattr(cls, name, wrapper)
    load = os.getloadavg()[0]
    try:
        t0 = time.perf_counter()
        sr = _simulate(args.scene, args.t_end)
        wall = time.perf_counter() - t0
    finally:
        for cls, name, inner in saved:
            setattr(cls, name, inner)
        if args.numpy:
            ContactBody.compiled = True
    res = sr.result
    rows = [{"component": k[0], "method": k[1], "calls": v[0], "us_per_call": 1e6 * v[1] / max(v[0], 1),
             "total_s": v[1]} for k, v in sorted(acc.items())]
    args.out.mkdir(parents=True, exist_ok=True)
    write_table(pd.DataFrame(rows), args.out / "contact_cost", fmt="csv")
    summary = {"scene": args.scene, "t_end_s": sr.scene.resolved["scene"]["t_end_s"], "numpy_path": args.numpy,
               "simulator": str(Path(simulator.__file__).parent), "load_average_1min": load, "wall_s": wall,
               "status": res.status, "steps": res.steps, "rejected_steps": res.rejected_steps,
               "ms_per_step": 1e3 * wall / max(res.steps, 1), "calls": rows}
    write_json(summary, args.out / "contact_cost.json")
    print(f"{res.status}: {res.steps} steps, {wall:.3g} s wall ({summary['ms_per_step']:.3g} ms/step), "
          f"load {load:.2f}; simulator from {summary['simulator']}")
    for r in rows:
        print(f"  {r['component']:28s} {r['method']:14s} {r['calls']:7d} calls {r['us_per_call']:9.1f} us")
    return 0 if res.status == "finished" else 1


def main(argv=None) -> int:
    """Entry point for running this file as a script (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="_bench_contact.py", description=__doc__.splitlines()[0])
    configure(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.path = [p for p in sys.path if Path(p).resolve() != Path(__file__).resolve().parent]
    sys.exit(main())
