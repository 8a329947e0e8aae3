"""``nica-mission benchmark functions|planner``: the paper's comparisons (Table 3 and Fig. 8).

``benchmark functions`` runs ICA, NICA, PSO and GA on F1-F4 (20 runs, population 100, 100 iterations by
default), prints Table 3 with the paper's values and the true minima beside ours, and writes a convergence
PNG per function. ``benchmark planner`` runs the four algorithms on planning scenarios at an equal evaluation
budget and writes the Fig. 8 plot. Figures go to ``benchmarks-out/`` in the current folder unless ``--plots`` /
``--plot`` say where (made when first needed: a benchmark never scatters files over the folder it runs in),
and every file written is named in the output. Heavy modules are imported inside the command functions.
"""

from __future__ import annotations

import os
import sys


#: where figures go unless a flag says otherwise (relative to the current folder)
OUT_DIR = "benchmarks-out"


def _default_dir() -> str:
    """``benchmarks-out/`` in the current folder, made when a figure is first written there."""
    from ..errors import SpecError

    try:
        os.makedirs(OUT_DIR, exist_ok=True)
    except OSError as exc:
        raise SpecError(f"cannot make {OUT_DIR}/ for the figures ({exc.strerror or exc}); give --plots/--plot or "
                        "--no-plots") from None
    return OUT_DIR


def register(sub) -> None:
    p = sub.add_parser("benchmark", help="the paper's comparisons: NICA against ICA, PSO and GA",
                       description="NICA against ICA, PSO and GA on the paper's functions or on missions.")
    bsub = p.add_subparsers(dest="benchmark_command", metavar="WHAT")

    f = bsub.add_parser("functions", help="Table 3: F1-F4, average/median best-so-far, mean fitness")
    _common(f, runs=20)
    f.add_argument("--iterations", type=int, default=100, help="generations per run (default 100)")
    f.add_argument("--evaluations", type=int,
                   help="an equal evaluation budget per run instead of the iteration limit")
    f.add_argument("--population", type=int, default=100, help="population of every algorithm (default 100)")
    f.add_argument("--functions", default="F1,F2,F3,F4", help="comma-separated subset (default F1,F2,F3,F4)")
    f.add_argument("--plots", metavar="DIR",
                   help=f"directory for convergence_F<n>.png (default: {OUT_DIR}/, made if missing)")
    f.add_argument("--no-plots", action="store_true", help="write no PNG")
    f.set_defaults(func=run_functions)

    q = bsub.add_parser("planner", help="Fig. 8: the four algorithms on missions at equal evaluations")
    q.add_argument("specs", nargs="*", metavar="SPEC", help="mission specs (default missions/north_tehran.toml)")
    _common(q, runs=20)
    q.add_argument("--evaluations", type=int,
                   help="evaluation budget per run (default: the spec's population x (iterations + 1))")
    q.add_argument("--population", type=int, help="population of every algorithm (default: the spec's)")
    q.add_argument("--plot", metavar="PATH",
                   help=f"Fig. 8 PNG (default {OUT_DIR}/fig8_<mission>.png, one per spec; the folder is made if "
                        "missing)")
    q.add_argument("--no-plots", action="store_true", help="write no PNG")
    q.set_defaults(func=run_planner)

    p.set_defaults(func=lambda args: _usage(p))


def _common(p, runs: int) -> None:
    p.add_argument("--runs", type=int, default=runs, help=f"independent runs per algorithm (default {runs})")
    p.add_argument("--algorithms", default="ica,nica,pso,ga", help="comma-separated (default ica,nica,pso,ga)")
    p.add_argument("--seed", type=int, default=0, help="base seed; run r uses seed (SEED, r) (default 0)")
    p.add_argument("--option", action="append", default=[], metavar="[ALG.]KEY=VALUE",
                   help="algorithm option, e.g. nica.alpha=0.5 or w_max=0.4 (every algorithm that has it)")
    p.add_argument("--workers", type=int, default=1, help="local processes for independent runs (default 1)")
    p.add_argument("--dask", metavar="ADDRESS", help="send the runs to this Dask scheduler (tcp://host:8786)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH ('-' for stdout)")


def _usage(p) -> int:
    p.print_help(sys.stderr)
    return 2


def _names(text: str, what: str) -> list[str]:
    from ..errors import SpecError

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise SpecError(f"--{what}: give at least one name")
    if len(set(names)) != len(names):
        raise SpecError(f"--{what}: a name is repeated in {text!r}")
    return names


def _positive(value, flag: str) -> None:
    from ..errors import SpecError

    if value is not None and value < 1:
        raise SpecError(f"{flag}: expected a whole number >= 1, got {value}")


def _options(args) -> dict:
    from ._common import parse_option

    return dict(parse_option(o) for o in args.option)


def _algorithms(args) -> list[str]:
    from ..errors import SpecError
    from ..optimizers import ALGORITHMS

    algs = [a.lower() for a in _names(args.algorithms, "algorithms")]
    bad = [a for a in algs if a not in ALGORITHMS]
    if bad:
        raise SpecError(f"--algorithms: unknown {bad[0]!r} (known: {', '.join(ALGORITHMS)})")
    return algs


def _check_outputs(args, plots: list[str], *, plot_flag: str) -> None:
    """Before the runs: every file the command will write can be written (nica_mission.output)."""
    from ..output import check_target

    if args.json and args.json != "-":
        check_target(args.json, flag="--json")
    for path in plots:
        check_target(path, flag=plot_flag, extensions=(".png",))


def _write_json(path: str, obj) -> None:
    import json

    text = json.dumps(obj, indent=2, allow_nan=False)
    if path == "-":
        print(text)
        return
    from ..output import write_file   # the one writer: atomic, and as readable as any other file

    write_file(path, text + "\n", flag="--json")


def run_functions(args) -> int:
    from .. import comparison as cmp
    from ..errors import SpecError
    from ..optimizers.functions import FUNCTIONS

    for value, flag in ((args.runs, "--runs"), (args.population, "--population"), (args.workers, "--workers"),
                        (args.evaluations, "--evaluations")):
        _positive(value, flag)
    if args.iterations is not None and args.iterations < 0:
        raise SpecError(f"--iterations: expected a whole number >= 0, got {args.iterations}")
    functions = [n.upper() for n in _names(args.functions, "functions")]
    bad = [n for n in functions if n not in FUNCTIONS]
    if bad:
        raise SpecError(f"--functions: unknown {bad[0]!r} (known: {', '.join(FUNCTIONS)})")
    if not args.no_plots and args.plots is not None and not os.path.isdir(args.plots):
        raise SpecError(f"--plots: {args.plots} is not a directory")
    folder = None if args.no_plots else (args.plots if args.plots is not None else _default_dir())
    _check_outputs(args, [] if folder is None else [os.path.join(folder, f"convergence_{f}.png")
                                                    for f in functions], plot_flag="--plots")
    algorithms = _algorithms(args)
    iterations = None if args.evaluations is not None else args.iterations
    runs = cmp.function_runs(functions, algorithms, runs=args.runs, iterations=iterations,
                             evaluations=args.evaluations, population=args.population, seed=args.seed,
                             options=_options(args))
    results, seconds = _run(runs, args, "benchmark functions")
    summary = cmp.summarize_functions(results, seconds)
    budget = (f"{args.evaluations} evaluations" if args.evaluations is not None
              else f"{args.iterations} iterations")
    out = sys.stderr if args.json == "-" else sys.stdout
    print(f"Table 3: {args.runs} runs, population {args.population}, {budget}, seed {args.seed}; "
          f"{seconds:.2f} s", file=out)
    print(file=out)
    print(cmp.format_table3(summary, args.runs), file=out)
    if folder is not None:
        for fname in functions:
            path = os.path.join(folder, f"convergence_{fname}.png")
            f = FUNCTIONS[fname]
            cmp.plot_convergence(cmp.convergence_curves(results, fname), path,
                                 title=f"{fname}: mean best-so-far over {args.runs} runs",
                                 reference=f.true_minimum)
            print(f"wrote {path}", file=out)
    if args.json:
        _write_json(args.json, summary)
        if args.json != "-":
            print(f"wrote {args.json}", file=out)
    return 0


def _run(runs, args, label):
    """All runs (serial, processes or Dask, as the flags say) under a progress bar; results and wall seconds."""
    import time

    from .. import comparison as cmp
    from ._common import Progress

    bar = Progress(len(runs), label)
    t0 = time.perf_counter()
    try:
        # progress(done, total): the bar knows its total, so the second number is not shown again
        results = cmp.run_all(runs, workers=args.workers, dask=args.dask, progress=lambda done, _total: bar(done))
    finally:
        bar.close()
    return results, time.perf_counter() - t0


def run_planner(args) -> int:
    from .. import comparison as cmp
    from ..errors import SpecError
    from ..spec import load_spec
    from ._common import default_spec_path

    for value, flag in ((args.runs, "--runs"), (args.population, "--population"), (args.workers, "--workers"),
                        (args.evaluations, "--evaluations")):
        _positive(value, flag)
    specs = args.specs or [default_spec_path()]
    if args.plot and len(specs) > 1 and not args.no_plots:
        raise SpecError(f"--plot: give one spec, or leave --plot out to get {OUT_DIR}/fig8_<mission>.png per spec")
    folder = None if args.no_plots or args.plot else _default_dir()
    algorithms = _algorithms(args)
    options = _options(args)
    runs, meta = [], []
    for path in specs:
        spec = load_spec(path)
        population = args.population or spec.planner.population
        evaluations = args.evaluations or (spec.planner.max_evaluations
                                           or population * (spec.planner.iterations + 1))
        label = spec.mission.name
        if any(m["label"] == label for m in meta):
            label = f"{label} ({path})"
        runs += cmp.planner_runs(os.path.abspath(path), algorithms, runs=args.runs, evaluations=evaluations,
                                 population=population, seed=args.seed, options=options, label=label)
        meta.append({"label": label, "spec": path, "evaluations": evaluations, "population": population})
    _check_outputs(args, [] if args.no_plots else [args.plot or os.path.join(folder, f"fig8_{_slug(m['label'])}.png")
                                                   for m in meta],
                   plot_flag="--plot")
    results, seconds = _run(runs, args, "benchmark planner")
    summary = cmp.summarize_planner(results, seconds)
    summary["budgets"] = {m["label"]: {"spec": m["spec"], "evaluations": m["evaluations"],
                                       "population": m["population"], "runs": args.runs} for m in meta}
    out = sys.stderr if args.json == "-" else sys.stdout
    print(f"Planner comparison: {args.runs} runs per algorithm, equal evaluation budgets; {seconds:.1f} s",
          file=out)
    for m in meta:
        print(f"  {m['label']}: {m['evaluations']} evaluations per run, population {m['population']}", file=out)
    print(file=out)
    print(cmp.format_planner(summary), file=out)
    if not args.no_plots:
        for m in meta:
            path = args.plot or os.path.join(folder, f"fig8_{_slug(m['label'])}.png")
            cmp.plot_convergence(cmp.convergence_curves(results, m["label"]), path,
                                 title=f"{m['label']} (Fig. 8): best cost, mean of {args.runs} runs",
                                 ylabel="best mission time, s (feasible runs)",
                                 log=True, dashed=cmp.convergence_curves(results, m["label"], stat="median"))
            print(f"wrote {path}", file=out)
    if args.json:
        _write_json(args.json, summary)
        if args.json != "-":
            print(f"wrote {args.json}", file=out)
    return 0


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)
