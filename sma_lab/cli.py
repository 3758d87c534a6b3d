"""The `sma-lab` command: reproduce, compare, tune, fit, sweep, bench, rig-data, student, answers, site,
emulate, identify-bench.

Exit status 0 on success, 2 on bad input with a one-line message naming the problem, 1 when a
bench trips or its link fails (identify-bench), 130 on Ctrl-C and 143 on SIGTERM (`emulate`, a
server, ends with 0 on Ctrl-C, its way to stop).

One error path for every command: a user-caused failure (a file that is missing, unreadable, in
the wrong encoding or schema, a number out of range, an output that cannot be written) ends with
``sma-lab CMD: error: ...`` on one line and status 2; where outputs go is checked before the work
starts. Ctrl-C ends with status 130 and SIGTERM with 143 (128 + the signal's number), each with one
line. Every file is written atomically (a temporary file, then a rename), so an interrupted
command leaves no half-written file: the commands that write at the end (reproduce, compare, fit,
tune's document) leave theirs as they were; those that keep work as it finishes (sweep's points,
tune's --cache, bench's JSON per benchmark, answers per notebook, site's pages, identify-bench's
log) keep what was finished and say so.
"""

from __future__ import annotations

import argparse
import signal
import sys


class UsageError(ValueError):
    """Bad input from the command line (exit status 2)."""


class Terminated(BaseException):
    """SIGTERM, raised where the program runs so that clean-up code runs (exit status 143).

    A BaseException like KeyboardInterrupt: no ``except Exception`` swallows it.
    """


def _on_sigterm(signum, frame):
    raise Terminated


def _signal_behind(e: BaseException | None) -> BaseException | None:
    """The KeyboardInterrupt or Terminated behind an exception that a C extension raised instead.

    CasADi's conversion of a result to numpy (``DM.__array__``) reports a Ctrl-C that arrives
    inside it as a ``SystemError`` ("returned a result with an exception set") caused by the
    KeyboardInterrupt. The program still has to stop as interrupted, with status 130.
    """
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, (KeyboardInterrupt, Terminated)):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def _progress(msg: str) -> None:
    print(msg, flush=True)


def _cmd_reproduce(args) -> int:
    from .reproduce import reproduce

    res = reproduce(args.out, quick=args.quick, sections=args.section, log=_progress, compiled=args.compiled)
    sections = [k for k in res if k not in ("quick", "sma_lab_version", "timings_s")]
    print(f"wrote {args.out}/results.json ({', '.join(sections)})")
    return 0


def _cmd_student(args) -> int:
    from .course import make_assignment

    written = make_assignment(args.src, args.out, log=print, force=args.force)
    nbs = sum(1 for w in written if w.suffix == ".ipynb")
    zips = sum(1 for w in written if w.suffix == ".zip")
    print(f"wrote {nbs} student notebooks into {args.out}"
          + (f" and {zips} otter-grader autograders into {args.out}/autograder" if zips else ""))
    return 0


def _cmd_answers(args) -> int:
    from .course import record_answers
    from .selfcheck import answers_path

    out = args.out or answers_path()
    done = record_answers(args.src, out, names=args.notebook, log=lambda m: print(m, flush=True))
    print(f"recorded the answers of {len(done)} notebooks into {out}")
    return 0


def _cmd_site(args) -> int:
    from .course import build_site

    pages = build_site(args.src, args.out, names=args.notebook, log=lambda m: print(m, flush=True))
    figures = sum(p["figures"] for p in pages.values())
    print(f"built {len(pages)} pages ({figures} figures) into {args.out}/index.html")
    return 0


def _cmd_rig_data(args) -> int:
    from .io import RIG_DATA_TS, check_output_file, write_rig_csv

    check_output_file(args.out, "--out", overwrite=args.force)
    Ts = RIG_DATA_TS if args.Ts is None else args.Ts
    path, rows = write_rig_csv(args.out, seed=args.seed, Ts=Ts, force=args.force)
    print(f"wrote {path} ({rows} rows, seed {args.seed}, Ts {Ts:g} s)")
    return 0


def _cmd_bench(args) -> int:
    from .bench import run

    argv = ["--out", args.out] + [a for n in (args.only or []) for a in ("--only", n)]
    return run.main(argv + (["--quick"] if args.quick else []))


def _file_state(path):
    """(inode, size, mtime) of a file, or None: whether a command replaced it."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _load_rig(path):
    from .plants.rig import load_rig_params

    return load_rig_params(path)


def _cmd_compare(args) -> int:
    from ._checks import check_seed
    from .io import atomic_write_text, check_output_file, json_text
    from .pipeline import compare_summary
    from .plants.rig import DEFAULT_RIG
    from .tuning_protocol import beside, load_tuning_file, stored_for_rig

    # refuse before spending the run's time
    inputs = tuple(f for f in (args.rig, args.tuning) if f is not None)
    out = check_output_file(args.json, "--json", overwrite=args.force, inputs=inputs)
    params = DEFAULT_RIG if args.rig is None else _load_rig(args.rig)
    check_seed(args.seed, "--seed")
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    own = None if args.rig is None else beside(args.rig)  # where `sma-lab tune --plant RIG` writes
    if args.tuning is not None:
        tuning = load_tuning_file(args.tuning, params)
    elif own is not None and own.is_file():
        try:
            tuning = load_tuning_file(own, params)
        except ValueError as e:  # found, not given: say where it came from and what to do
            raise ValueError(f"{e}; it sits beside {args.rig}, where `sma-lab tune --plant {args.rig}` "
                             "writes: tune the rig again, or move it away") from None
    else:
        tuning = "stored"
        if stored_for_rig(params) is None:
            rig = args.rig or "RIG.json"
            print(f"note: no tuning is stored for this rig, so every controller runs with the default rig's "
                  f"tuning carried over (the EKF-MPC's normalised weights and the feedforward's knobs as "
                  f"they are, the PI as the same multiples of this rig's relay ZN-PI), none tuned on this "
                  f"rig. For a tuning of its own, run `sma-lab tune --plant {rig} --workers 2` (10-15 min "
                  f"on two cores): it writes {beside(rig)}, which compare then uses", file=sys.stderr)
    if isinstance(tuning, dict) and tuning.get("quick"):
        print(f"note: {tuning['path']} is a --quick smoke run of the protocol (10 s levels, one seed, a "
              "narrow grid), not a tuning to score by", file=sys.stderr)
    doc = {"rig": args.rig, **compare_summary(params, seed=args.seed, quick=args.quick, seeds=args.seeds,
                                              oracle=not args.no_oracle, compiled=args.compiled,
                                              tuning=tuning)}
    atomic_write_text(out, json_text(doc), overwrite=args.force)
    avg = {n: c["average"]["rmse"] for n, c in doc["controllers"].items()}
    print("levels " + ", ".join(f"{v:g}" for v in doc["levels"]) + " N/m; average RMSE "
          + ", ".join(f"{n} {v:.3f}" for n, v in avg.items()) + f" N/m; wrote {out}")
    worst = {n: v for n, c in doc["controllers"].items()
             if (v := c["average"].get("limit_cycle_pp_max")) is not None}
    if worst:
        # --quick's levels are no longer than the window judged (metrics.DEFAULT_CYCLE_S)
        print("worst limit cycle (any seed and level) " + ", ".join(f"{n} {v:.2f}" for n, v in worst.items())
              + " N/m" + (" (--quick's 10 s levels: the window is the whole level, so this is the step's "
                          "transient, not a hunt)" if args.quick else ""))
    if doc.get("tuning"):
        print(f"tuning: {doc['tuning']}")
    return 0


def _cmd_tune(args) -> int:
    import shlex
    from pathlib import Path

    from ._checks import check_number
    from .io import check_output_dir, check_output_file
    from .tuning_protocol import CONTROLLERS, beside, default_out, tune

    _require("pandas")  # the tuning's sweeps make their tables with it
    if args.plant in ("paper", "rig"):
        name, params, inputs, rig_file = args.plant, None, (), None
    else:
        rig_file = args.plant
        if not Path(rig_file).exists():
            raise ValueError(f"--plant {rig_file}: neither paper, rig nor a rig file (no such file)")
        name, params, inputs = Path(rig_file).stem, _load_rig(rig_file), (rig_file,)
        if name in ("paper", "rig"):
            raise ValueError(f"--plant {args.plant}: a rig file may not be named {name}.json")
    out = default_out(name, args.quick, rig_file) if args.out is None else Path(args.out)
    check_output_file(out, "--out", overwrite=True, inputs=inputs)
    if args.cache is not None:
        check_output_dir(args.cache, "--cache")  # before the tuning starts, not at its first sweep
    before = _file_state(out)

    def interrupted() -> str:  # the document is written once, at the end; the cache's runs as they come
        if _file_state(out) != before:
            return f"{out} was written"
        kept = (f"; the runs so far are kept in {args.cache} (the same command computes only the missing "
                "ones)") if args.cache else ""
        return f"{out} is as it was{kept}"

    args.on_interrupt = interrupted
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    command = "sma-lab tune " + " ".join(shlex.quote(a) for a in args.argv)
    only = CONTROLLERS if not args.only else tuple(args.only)
    for c in only:
        if c not in CONTROLLERS:
            raise ValueError(f"--only {c}: not one of {', '.join(CONTROLLERS)}")
    regenerate = f"sma-lab tune --plant {shlex.quote(args.plant)}" + (" --quick" if args.quick else "")
    for flag, price in (("--tv-cost", args.tv_cost), ("--lc-cost", args.lc_cost)):  # the objective's prices
        if price is not None:
            regenerate += f" {flag} {check_number(flag, price, nonneg=True):g}"
    if not args.screen:
        regenerate += " --no-screen"
    doc = tune(name, params, out=out, workers=args.workers, quick=args.quick, controllers=only,
               command=command, regenerate=regenerate, cache=args.cache, tv_cost=args.tv_cost,
               lc_cost=args.lc_cost, screen_round=args.screen, force=args.force)
    for c, r in doc["controllers"].items():
        ext = f"; extended {len(r['extended'])}x" if r["extended"] else ""
        if r.get("screen") and r["screen"]["lc_worst"] is not None:
            ext += f"; screening round's worst limit cycle {r['screen']['lc_worst']:.2f} N/m"
            if r["screen"].get("passed") is False:  # pick() kept the best of those that failed
                ext += " (no candidate passed the screen: the best score kept" + (
                    "; --quick's 10 s levels judge the step's transient" if args.quick else "") + ")"
        print(f"{c}: {r['chosen']} score {r['score']:.4f} N/m{ext}")
    print(f"wrote {out} ({doc['wall_s']} s)")
    if params is not None:  # a rig file: how to score it (compare finds the default full run's file)
        found = not args.quick and (args.out is None or out.resolve() == beside(args.plant).resolve())
        given = "" if found else f" --tuning {shlex.quote(str(out))}"
        print(f"score it on Table 5: sma-lab compare --rig {shlex.quote(args.plant)}{given} "
              "--json RESULT.json")
    return 0


# a fit is "long" (a progress bar on a terminal) from this many sample evaluations (rows x
# particles x (swarm iterations + 1)), a few seconds with the compiled loops (986 rows, 40
# particles and 150 iterations, 6e6: 1.3 s of swarm), some 4x that with numpy's
LONG_FIT_WORK = 5e6


def wants_progress(asked: bool, rows: int, particles: int, iters: int, tty: bool) -> bool:
    """Whether `sma-lab fit` shows its progress bar: when asked (--progress), or on a terminal when
    the fit is long (LONG_FIT_WORK).

    Parameters
    ----------
    asked : bool
        --progress was given.
    rows, particles, iters : int
        Rows fitted, swarm size and iterations.
    tty : bool
        stderr is a terminal.

    Returns
    -------
    bool
        Show the bar.
    """
    return bool(asked) or (tty and rows * particles * (iters + 1) >= LONG_FIT_WORK)


def _cmd_fit(args) -> int:
    from ._checks import check_int, check_seed
    from .identify import EXTEND_ROUNDS, MIN_SAMPLES, PSOOptions, fit
    from .identify.fit import MAX_FIT_ROWS, read_fit_columns
    from .io import atomic_write_text, check_output_file, json_text

    # everything that can be known before the fit is checked before it
    out = check_output_file(args.json, "--json", overwrite=args.force, inputs=(args.file,))
    check_int("--particles", args.particles, lo=2)  # the options' names, not PSOOptions' fields
    check_int("--iters", args.iters, lo=1)
    if args.seed is not None:
        check_seed(args.seed, "--seed")
    options = PSOOptions(n_particles=args.particles, iters=args.iters)
    max_rows = MAX_FIT_ROWS if args.max_rows is None else args.max_rows
    if isinstance(max_rows, int) and max_rows < MIN_SAMPLES:
        raise UsageError(f"--max-rows must be at least {MIN_SAMPLES}, got {max_rows}")
    if args.extend is not None and args.extend < 0:
        raise UsageError(f"--extend must be 0 or more rounds, got {args.extend}")
    cols = read_fit_columns(args.file, args.input, args.output, flip_output=args.flip_output,
                            time_col=args.time, max_rows=max_rows)
    if cols.row_step > 1:
        print(f"{args.file}: {cols.rows_in_file} rows, more than --max-rows {max_rows}: fitting one row "
              f"in {cols.row_step} ({cols.T.size} rows)", flush=True)
    progress = wants_progress(args.progress, cols.T.size, args.particles, args.iters, sys.stderr.isatty())
    options = PSOOptions(n_particles=args.particles, iters=args.iters, progress=progress)
    print(f"{args.file}: fitting the {args.model.upper()} to {cols.T.size} rows ({args.particles} particles, "
          f"up to {args.iters} iterations)", flush=True)
    res = fit(cols.T, cols.y, args.model, options=options, refine_fit=False if args.no_refine else None,
              seed=args.seed, extend=EXTEND_ROUNDS if args.extend is None else args.extend)
    doc = {"file": str(args.file), "input": args.input, "output": args.output,
           "flip_output": bool(args.flip_output), "rows_in_file": cols.rows_in_file,
           "row_step": cols.row_step, **res.to_dict()}
    atomic_write_text(out, json_text(doc), overwrite=args.force)
    for e in res.extensions:
        print(f"box extended where the fit ended on a bound: {'; '.join(e['extended'])} (MSE {e['mse']:.4g})")
    if res.on_bound:
        print(f"on a bound of the box: {', '.join(res.on_bound)}")
    print(f"{res.model}: rmse {res.metrics['rmse']:.4g}, aae {res.metrics['aae']:.4g}, "
          f"mrde {res.metrics['mrde_pct']:.2f} % over {res.n_samples} samples; wrote {out}")
    return 0


def _cmd_emulate(args) -> int:
    from ._checks import check_int
    from .plants.emulator import EmulatorServer, Faults, parse_listen
    from .plants.rig import DEFAULT_RIG

    host, port = parse_listen(args.listen)
    params = DEFAULT_RIG if args.rig is None else _load_rig(args.rig)
    drop = args.drop or 0.0
    garble = args.garble or 0.0
    if args.disconnect_after is not None:  # by the option's name, before Faults checks it as its field
        check_int("--disconnect-after", args.disconnect_after, lo=1)
    faults = Faults(drop_request=drop, drop_reply=drop, garble_request=garble, garble_reply=garble,
                    latency_s=args.latency or 0.0, disconnect_after=args.disconnect_after,
                    seed=args.fault_seed)
    server = EmulatorServer(host, port, params, seed=args.seed, Ts=args.Ts, T_max=args.tmax,
                            watchdog_ms=args.watchdog_ms, faults=faults)
    rig = "the default rig" if args.rig is None else args.rig
    extra = "; faults on" if faults.any else ""
    print(f"emulating {rig} (seed {args.seed}, Ts {server.Ts:g} s, lockstep{extra}) on {server.url}; "
          "Ctrl-C stops", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    print(f"stopped after {len(server.connections)} connection(s)", flush=True)
    return 0


def _cmd_identify_bench(args) -> int:
    from pathlib import Path

    from ._checks import check_number
    from .plants.bench import BenchError, SerialBench, identify_bench

    out = args.out
    if not str(out).lower().endswith(".csv"):
        raise ValueError(f"--out must name a .csv file, got {out!r}")
    check_number("--timeout", args.timeout, positive=True)  # before the bench, by the options' names
    if args.current is not None:
        check_number("--current", args.current, positive=True)
    try:
        with SerialBench(args.port, Ts=args.Ts, F_load_N=args.load_N,
                         l_s0_m=None if args.l_s0_mm is None else args.l_s0_mm / 1e3,
                         log=out, timeout_s=args.timeout) as bench:
            print(f"{bench.ident.model} firmware {bench.ident.firmware} at {args.port}: I_max "
                  f"{bench.limits.I_max:.3f} A, T_max {bench.ident.T_max_degC:.2f} degC, Ts {bench.Ts:g} s",
                  flush=True)
            try:
                rec = identify_bench(bench, A_f=args.A_f, I=args.current, T_amb=args.ambient,
                                     rest_s=args.rest_s, cool_margin=args.cool_margin, t_max=args.t_max)
            except ValueError as e:  # refused before the run, or found on the bench (its ambient)
                if not Path(out).exists():  # refused before anything was logged
                    raise
                raise ValueError(f"{e}; the run's log so far is kept in {out}: give another --out to run "
                                 "again") from None
            stats = bench.stats
    except BenchError as e:
        print(f"sma-lab identify-bench: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1
    print(f"wrote {rec.meta['log']}: {len(rec)} rows, heated at {rec.meta['I']:.3f} A until "
          f"t = {rec.meta['switch_off_s']:.2f} s (peak {rec.temperature_degC.max():.2f} degC), cooled to "
          f"{rec.temperature_degC[-1]:.2f} degC (ambient {rec.meta['T_amb']:.2f} degC); link: "
          f"{stats['requests']} requests, {stats['resends']} resent")
    print(f"fit it: sma-lab fit {rec.meta['log']} --input temperature_degC --output stiffness_N_per_m "
          "--json fit.json")
    return 0


def _cmd_sweep(args) -> int:
    import json

    from . import sweep

    if args.example:
        if args.grid is not None:
            raise UsageError("give either GRID.json or --example, not both")
        print(json.dumps(sweep.example_grid(), indent=2, allow_nan=False))
        print("# save it: sma-lab sweep --example > grid.json; run it: sma-lab sweep grid.json --out DIR\n"
              + "\n".join("# " + line for line in sweep.knob_table().splitlines()), file=sys.stderr)
        return 0
    if args.grid is None:
        raise UsageError("give GRID.json (or --example for a grid to start from)")
    _require("pandas")  # the sweep's table
    if args.out is None:
        raise UsageError("--out DIR is required with GRID.json")
    if args.serial and (args.scheduler is not None or args.workers is not None):
        raise UsageError("--serial runs here without Dask: leave out --scheduler and --workers")
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers sizes a LocalCluster; with --scheduler the cluster has its own workers")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    grid = sweep.load_grid(args.grid)
    try:
        res = sweep.run_sweep(grid, args.out, scheduler=args.scheduler, workers=args.workers,
                              serial=args.serial, retry_errors=args.retry_errors,
                              progress=not args.no_progress,
                              log=lambda m: print(m, file=sys.stderr, flush=True))
    except KeyboardInterrupt:
        from pathlib import Path

        done = len(list((Path(args.out) / "points").glob("*.json")))
        saved = f"{done} point{'s are' if done > 1 else ' is'} saved in {args.out}"
        say = (f"{saved}; rerun the same command to compute only the missing ones" if done
               else "no point was finished yet; rerun the same command to start")
        print(f"sma-lab sweep: interrupted; {say}", file=sys.stderr)
        return 130
    tables = ", ".join(f"{args.out}/{t}" for t in json.loads((res.out / "sweep.json").read_text())["tables"])
    print(f"{len(res.table)} rows ({res.errors} errors) in {tables}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .tuning_protocol import LC_COST, TV_COST

    p = argparse.ArgumentParser(prog="sma-lab", description=" ".join(__doc__.split("\n\n")[0].split()))
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reproduce", help="regenerate the paper's tables and figures")
    r.add_argument("--out", required=True, help="output folder (results.json, report.html and figures)")
    r.add_argument("--quick", action="store_true", help="small budgets for a smoke run")
    r.add_argument("--section", action="append",
                   help="run only this section: model, identification, ekf or control (repeatable); "
                        "the other sections of an earlier run in OUT are kept; an earlier run of the "
                        "other size (--quick or not) is refused")
    r.add_argument("--compiled", action="store_true",
                   help="the control section's MPCs compiled by cc (the same numbers, less time per solve; "
                        "about a minute of compiling per plant the first time on a machine)")
    r.set_defaults(func=_cmd_reproduce)

    st = sub.add_parser("student", help="student notebooks (solutions stubbed) and otter-grader autograders")
    st.add_argument("--src", default="notebooks", help="instructor notebooks (default: notebooks)")
    st.add_argument("--out", default="student", help="output folder (default: student)")
    st.add_argument("--force", action="store_true",
                    help="replace student copies that were edited since written (a student's work)")
    st.set_defaults(func=_cmd_student)

    an = sub.add_parser("answers", help="record the exercises' answers (hashed) from the notebooks")
    an.add_argument("--src", default="notebooks", help="instructor notebooks (default: notebooks)")
    an.add_argument("--out", default=None,
                    help="answer file (default: $SMA_LAB_ANSWERS if set, else sma_lab/data/answers.json)")
    an.add_argument("--notebook", action="append", help="record only this notebook (repeatable)")
    an.set_defaults(func=_cmd_answers)

    si = sub.add_parser("site", help="execute the notebooks and build the static course site")
    si.add_argument("--src", default="notebooks", help="the notebooks (default: notebooks)")
    si.add_argument("--out", default="site", help="the site's folder (default: site)")
    si.add_argument("--notebook", action="append", help="build only this notebook (repeatable)")
    si.set_defaults(func=_cmd_site)

    rd = sub.add_parser("rig-data", help="write the virtual rig's identification experiment as CSV")
    rd.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    rd.add_argument("--out", required=True,
                    help="CSV file to write (e.g. sma_lab/data/rig_identification.csv)")
    rd.add_argument("--Ts", type=float, default=None, help="sampling period in s (default 0.01)")
    rd.add_argument("--force", action="store_true", help="replace an existing file")
    rd.set_defaults(func=_cmd_rig_data)
    c = sub.add_parser("compare", help="the whole pipeline on a rig: identify, tune, run the controllers")
    c.add_argument("--rig", default=None, help="JSON of RigParams fields (missing ones: defaults)")
    c.add_argument("--json", required=True, help="where to write levels, controllers and identification")
    c.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    c.add_argument("--seeds", type=int, default=1,
                   help="noise seeds scored (seed, seed+1, ...; mean and 95%% interval; default 1)")
    c.add_argument("--no-oracle", action="store_true", help="skip the Oracle row")
    c.add_argument("--compiled", action="store_true",
                   help="the EKF-MPC's functions compiled by cc (the same numbers, less time per solve; "
                        "about a minute of compiling the first time on a machine)")
    c.add_argument("--quick", action="store_true",
                   help="10 s per level instead of 40 s, and the Oracle's quick search (one seed)")
    c.add_argument("--tuning", default=None,
                   help="a tuning document of this rig written by `sma-lab tune` (default: RIG.tuning.json "
                        "beside the rig file if there is one, else the one stored in the package for this "
                        "rig, else the default rig's carried over)")
    c.add_argument("--force", action="store_true", help="replace an existing --json file")
    c.set_defaults(func=_cmd_compare)
    tu = sub.add_parser("tune", help="tune every controller by the fair protocol and store the result")
    tu.add_argument("--plant", default="paper",
                    help="paper (default), rig, or a RIG.json of RigParams fields")
    tu.add_argument("--out", default=None,
                    help="the JSON (default: sma_lab/data/tuning/<plant>.json for the kit's plants, "
                         "RIG.tuning.json beside a rig file of one's own; --quick: "
                         "<plant>.quick.tuning.json, never a stored tuning)")
    tu.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: serial)")
    tu.add_argument("--quick", action="store_true", help="a smoke run: 10 s levels, one seed, a narrow grid")
    tu.add_argument("--only", action="append", default=None,
                    help="tune only this controller (repeatable); the others of an existing --out are kept")
    tu.add_argument("--tv-cost", type=float, default=None,
                    help="the objective's price of input variation [N/m per input range of mean step "
                         f"total variation] (default: the protocol's TV_COST, {TV_COST:g})")
    tu.add_argument("--lc-cost", type=float, default=None,
                    help="the objective's price of limit cycles [N/m per N/m of mean step limit-cycle "
                         f"amplitude] (default: the protocol's LC_COST, {LC_COST:g})")
    tu.add_argument("--screen", action=argparse.BooleanOptionalAction, default=True,
                    help="the screening round (default on; --no-screen: without it): every candidate "
                         "(each controller's chosen point, for the EKF-MPC each structure's) run on a "
                         "scan of the range in 4 N/m steps (SCREEN_LEVELS); the best one whose limit "
                         "cycle stays within LC_LIMIT on every level and whose input variation over the "
                         "scan within TV_RATIO_LIMIT x the PI's is kept (none passing: the best score, "
                         "said so)")
    tu.add_argument("--force", action="store_true",
                    help="replace an --out that holds anything but a tuning of this plant, objective, "
                         "run length (--quick) and screen setting (such a tuning is updated: the "
                         "controllers not re-tuned are kept)")
    tu.add_argument("--cache", default=None,
                    help="folder keeping every tuning run's points (a rerun of the same code computes "
                         "only the missing ones)")
    tu.set_defaults(func=_cmd_tune)
    sw = sub.add_parser("sweep", help="run a grid of closed-loop runs, EKF studies or fits on Dask")
    sw.add_argument("grid", nargs="?", default=None, help="the grid (JSON; see --example)")
    sw.add_argument("--out", default=None, help="results folder (a rerun computes only the missing points)")
    sw.add_argument("--scheduler", default=None,
                    help="address of a running Dask scheduler (default: a LocalCluster)")
    sw.add_argument("--workers", type=int, default=None,
                    help="LocalCluster worker processes (default: cores)")
    sw.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    sw.add_argument("--retry-errors", action="store_true", help="recompute the points recorded with an error")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--example", action="store_true", help="print a small grid to start from, and the knobs")
    sw.set_defaults(func=_cmd_sweep)
    b = sub.add_parser("bench", help="run the benchmarks against their peers (JSON per benchmark)")
    b.add_argument("--out", default="benchmarks/results", help="output folder (default: benchmarks/results)")
    b.add_argument("--only", action="append", help="run only this benchmark, e.g. identify (repeatable)")
    b.add_argument("--quick", action="store_true", help="smaller budgets for a smoke run")
    b.set_defaults(func=_cmd_bench)
    ft = sub.add_parser("fit", help="fit the GPI or SGPI model to a file's input and output columns")
    ft.add_argument("file", help="whitespace- or comma-separated table with a header row")
    ft.add_argument("--input", required=True, help="input column (temperature, degC)")
    ft.add_argument("--output", required=True, help="output column (e.g. stiffness or strain)")
    ft.add_argument("--model", choices=("sgpi", "gpi"), default="sgpi", help="default sgpi")
    ft.add_argument("--flip-output", action="store_true", help="fit max(y) - y (strain falling on heating)")
    ft.add_argument("--json", required=True, help="where to write the parameters and metrics")
    ft.add_argument("--seed", type=int, default=0, help="swarm seed (default 0)")
    ft.add_argument("--time", default=None,
                    help="time column that must increase (default: one named time, time_s or t, any case)")
    ft.add_argument("--particles", type=int, default=40, help="swarm size (default 40)")
    ft.add_argument("--iters", type=int, default=150, help="swarm iterations (default 150)")
    ft.add_argument("--no-refine", action="store_true", help="skip the SGPI's gradient refinement")
    ft.add_argument("--extend", type=int, default=None,
                    help="rounds of box extension where the fit ends on a bound the model does not set "
                         "(default sma_lab.identify.EXTEND_ROUNDS; 0 keeps the preset box)")
    ft.add_argument("--max-rows", type=int, default=None,
                    help="fit at most this many rows, one in k of a longer file (default 5000)")
    ft.add_argument("--progress", action="store_true",
                    help="show a progress bar (shown anyway on a terminal when the fit is long)")
    ft.add_argument("--force", action="store_true", help="replace an existing --json file")
    ft.set_defaults(func=_cmd_fit)
    em = sub.add_parser("emulate", help="serve the virtual rig over the bench protocol (TCP, lockstep)")
    em.add_argument("--listen", required=True, help="HOST:PORT, e.g. 127.0.0.1:5000 (port 0: any free one)")
    em.add_argument("--seed", type=int, default=0, help="the rig's noise seed (default 0)")
    em.add_argument("--rig", default=None, help="JSON of RigParams fields (missing ones: defaults)")
    em.add_argument("--Ts", type=float, default=0.1, help="emulated period in s, whole ms (default 0.1)")
    em.add_argument("--tmax", type=float, default=120.0, help="over-temperature cut-off, degC (default 120)")
    em.add_argument("--watchdog-ms", type=int, default=1000, help="watchdog timeout in ms (default 1000)")
    em.add_argument("--drop", type=float, default=None, help="probability a line is lost (each direction)")
    em.add_argument("--garble", type=float, default=None, help="probability a line has a bit flipped")
    em.add_argument("--latency", type=float, default=None, help="delay before each reply in s")
    em.add_argument("--disconnect-after", type=int, default=None, help="close a connection after N requests")
    em.add_argument("--fault-seed", type=int, default=0, help="seed of the injected faults (default 0)")
    em.set_defaults(func=_cmd_emulate)
    ib = sub.add_parser("identify-bench", help="the paper's identification run on a bench (rest, heat, cool)")
    ib.add_argument("--port", required=True, help="the bench: /dev/ttyACM0, COM3, socket://HOST:PORT")
    ib.add_argument("--out", required=True, help="the run's CSV log (a new file, as sma-lab fit reads)")
    ib.add_argument("--A-f", dest="A_f", type=float, required=True,
                    help="the spring's austenite finish temperature in degC: heating stops at this reading")
    ib.add_argument("--current", type=float, default=None, help="heating current, A (default: I_max)")
    ib.add_argument("--ambient", type=float, default=None,
                    help="ambient temperature in degC (default: the mean reading during the rest)")
    ib.add_argument("--rest-s", type=float, default=1.0, help="rest before heating in s (default 1)")
    ib.add_argument("--cool-margin", type=float, default=1.0, help="cool to ambient + this, degC (default 1)")
    ib.add_argument("--t-max", type=float, default=60.0, help="longest run in s (default 60)")
    ib.add_argument("--Ts", type=float, default=None, help="sampling period in s (default the bench's tmin)")
    ib.add_argument("--load-N", dest="load_N", type=float, default=None,
                    help="load force F_l in N for eq. 16 (default: stated by the bench)")
    ib.add_argument("--l-s0-mm", dest="l_s0_mm", type=float, default=None,
                    help="unloaded spring length l_s0 in mm for eq. 16 (default: stated by the bench)")
    ib.add_argument("--timeout", type=float, default=0.1, help="reply timeout, s (default 0.1)")
    ib.set_defaults(func=_cmd_identify_bench)
    return p


def _os_message(e: OSError) -> str:
    """One line for an OSError: the file and the system's reason (no errno, no traceback)."""
    where = e.filename if e.filename is not None else ""
    if e.filename2 is not None:
        where = f"{where} -> {e.filename2}"
    reason = e.strerror or str(e) or type(e).__name__
    return f"{where}: {reason[0].lower() + reason[1:]}" if where else reason


# modules of the optional extras (pyproject.toml) a command may need: a missing one is named with its extra
OPTIONAL_MODULES = {"dask": "cluster", "distributed": "cluster", "pandas": "cluster", "pyarrow": "cluster",
                    "bokeh": "cluster"}


def _require(*modules: str) -> None:
    """Refuse a command, before any work, whose optional modules are missing (named with their extra)."""
    import importlib.util

    for m in modules:
        if importlib.util.find_spec(m) is None:
            raise ModuleNotFoundError(f"No module named {m!r}", name=m)


# the commands that simulate the hysteresis model (and so load the compiled loops)
SIMULATING = frozenset({"reproduce", "compare", "tune", "sweep", "bench", "fit", "identify-bench",
                        "rig-data"})


def main(argv=None) -> int:
    """Run the command line (argv: the arguments after the program name; default sys.argv[1:]).

    Parameters
    ----------
    argv : list of str, optional
        The arguments.

    Returns
    -------
    int
        The exit status: 0, 2 (bad input), 130 (Ctrl-C) or 143 (SIGTERM).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)[1:]  # after the command's name
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        pass
    say = f"sma-lab {args.command}"
    from ._signals import redelivered_signals
    from .io import writes_completed

    writes = writes_completed()
    try:
        try:
            # a handler's exception raised in a finalizer is dropped by Python: sent again (_signals)
            with redelivered_signals({KeyboardInterrupt: signal.SIGINT, Terminated: signal.SIGTERM}):
                if args.command in SIMULATING:
                    from .models._compiled import warm

                    warm()  # numba's imports now, before the long work (sma_lab.models._compiled.warm)
                return args.func(args)
        except SystemError as e:
            signalled = _signal_behind(e)
            if signalled is None:
                raise
            raise signalled from None
    except ValueError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"{say}: error: {msg}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as e:
        extra = OPTIONAL_MODULES.get((e.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"{say}: error: needs {e.name}, of the kit's '{extra}' extra: pip install "
              f"'sma-lab[{extra}]' (or pip install -e '.[{extra}]' in a clone)", file=sys.stderr)
        return 2
    except OSError as e:  # the file system said no: one line naming the file
        # the kit's own FileExistsError ("X exists; pass --force") carries no filename
        msg = str(e).splitlines()[0] if e.filename is None and str(e) else _os_message(e)
        print(f"{say}: error: {msg}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as e:
        # a signal during the final write is delivered once that write is complete
        if getattr(args, "on_interrupt", None) is not None:  # the command says what it kept
            done = args.on_interrupt()
        else:
            done = "nothing was written" if writes_completed() == writes else "its results were written"
        how, status = (("interrupted", 130) if isinstance(e, KeyboardInterrupt)
                       else ("terminated", 128 + signal.SIGTERM))
        print(f"\n{say}: {how}; {done}", file=sys.stderr)
        return status
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        _forget_handled_interrupts()


def _forget_handled_interrupts() -> None:
    """Clear CPython's "unhandled KeyboardInterrupt" flag, which a handled Ctrl-C can leave set.

    CPython (3.11) sets the flag whenever a KeyboardInterrupt leaves code that eval() or exec() ran
    from a string (numpy.f2py's import evaluates several), even when a caller handles it, and
    ``python -m sma_lab.cli`` then ends the process by SIGINT instead of with the status returned
    (the installed ``sma-lab`` script exits before the flag is read). Evaluating a string resets it.
    """
    eval("None")  # resets the flag on entry, and None raises nothing that would set it again


if __name__ == "__main__":
    sys.exit(main())
