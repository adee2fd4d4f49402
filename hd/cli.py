"""The ``hd`` command line: ``train``, ``list``, ``bench``, ``sweep``, ``report``, ``imagine`` (``--help``
on each)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

USAGE = """usage: hd COMMAND [hydra overrides]

commands:
  train    train one agent (or a Hydra multirun with -m)      hd train env=dmc/walker_walk budget=smoke
  list     show the options of every config group             hd list
  bench    time training updates, env frames/s, replay, RSS   hd bench agent.size=s env.obs=pixels
  sweep    run sweeps/NAME.yaml, resumable, failures listed   hd sweep ablation budget=smoke seed=0,1
  report   curves and score tables of the runs under PATHs    hd report runs/dmc
  imagine  PNG of a run's world-model predictions vs truth    hd imagine RUN_DIR --steps 30

Run `hd COMMAND --help` for details.
"""

TRAIN_HELP = """usage: hd train [KEY=VALUE ...] [-m]

Train one agent; the run directory (under runs/, from env, agent, size, weighting, budget and seed)
gets config.yaml, curve.csv, metrics.jsonl, checkpoints/ and status.json. Re-running the same command
resumes from the latest checkpoint; a finished run is skipped.

With no overrides this is the quickstart: DreamerV3 with HarmonyDream's harmonizers on DMC cartpole
swingup from proprio state, a CPU-sized model and 50k frames (under an hour on 2 CPU cores).

examples:
  hd train
  hd train env=dmc/walker_walk env.obs=state agent.size=xs seed=1
  hd train env=dmc/cartpole_swingup budget=smoke agent.size=tiny
  hd train -m seed=0,1,2              # a multirun over seeds

config groups: env, agent, weighting, budget, logger (see `hd list`); any key can be set, e.g.
train.train_ratio=256 agent.model_opt.lr=3e-4. Print the composed config with `hd train --cfg job`.
"""


def _train(args: Sequence[str]) -> int:
    if any(a in ("-h", "--help") for a in args):
        print(TRAIN_HELP)
        return 0
    from hd.app import run_hydra
    from hd.overrides import check_overrides

    error = check_overrides(args)
    run_dir = None if error else _single_run_dir(args)
    if run_dir is not None:
        error = _unwritable(run_dir)  # before Hydra creates it
    if error:
        print(f"hd train: {error}", file=sys.stderr)
        return 2
    created = _missing_directories(run_dir) if run_dir is not None else []
    try:
        return run_hydra(args)
    finally:  # Hydra creates the run directory before hd runs: a run that wrote nothing leaves none
        for path in created:
            try:
                path.rmdir()
            except OSError:  # not empty (the run wrote files) or already gone
                break


def _single_run_dir(args: Sequence[str]) -> Path | None:
    """The directory of a single run (None for a multirun or a command that only prints)."""
    if any(a in ("-m", "--multirun", "--cfg", "-c", "--info") for a in args):
        return None
    from hd.config import resolve_run_dir

    return resolve_run_dir([a for a in args if not a.startswith("-")])


def _unwritable(path: Path) -> str | None:
    from hd.errors import HdError
    from hd.rundir import check_writable

    try:
        check_writable(path)
    except HdError as exc:
        return str(exc)
    return None


def _missing_directories(path: Path) -> list[Path]:
    """``path`` and those of its ancestors that do not exist yet, deepest first."""
    missing = []
    for candidate in (path.absolute(), *path.absolute().parents):
        if candidate.exists():
            break
        missing.append(candidate)
    return missing


def _list(args: Sequence[str]) -> int:
    from hd.listing import LIST_HELP, render_listing

    if any(a in ("-h", "--help") for a in args):
        print(LIST_HELP)
        return 0
    print(render_listing())
    return 0


def _bench(args: Sequence[str]) -> int:
    from hd.bench import BENCH_HELP, main

    if any(a in ("-h", "--help") for a in args):
        print(BENCH_HELP)
        return 0
    return main(list(args))


def _sweep(args: Sequence[str]) -> int:
    from hd.sweep import SWEEP_HELP, run_sweep

    if not args or any(a in ("-h", "--help") for a in args):
        print(SWEEP_HELP)
        return 0 if args else 2
    return run_sweep(args[0], args[1:])


def _report(args: Sequence[str]) -> int:
    from hd.report import REPORT_HELP, main

    if any(a in ("-h", "--help") for a in args):
        print(REPORT_HELP)
        return 0
    return main(list(args))


def _imagine(args: Sequence[str]) -> int:
    from hd.imagine import IMAGINE_HELP, main

    if not args or any(a in ("-h", "--help") for a in args):
        print(IMAGINE_HELP)
        return 0 if args else 2
    return main(list(args))


COMMANDS: dict[str, Callable[[Sequence[str]], int]] = {
    "train": _train, "list": _list, "bench": _bench, "sweep": _sweep, "report": _report,
    "imagine": _imagine,
}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    command, rest = args[0], args[1:]
    if command not in COMMANDS:
        print(f"hd: unknown command {command!r}; valid: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    return COMMANDS[command](rest)


if __name__ == "__main__":
    sys.exit(main())
