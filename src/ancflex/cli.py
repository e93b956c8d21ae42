"""The ``ancflex`` command line.  Thin: parse, call the library, write results, map errors."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import click
import numpy as np

from .errors import AncflexError, AncflexWarning, InputError

#: exit codes: 0 success; 1 a numerical failure (Newton, singular system; results written so
#: far are kept); 2 bad input (scenario, option, file); 3 an internal error (a bug: report it)
EXIT_NUMERICAL, EXIT_INPUT, EXIT_INTERNAL = 1, 2, 3


def _fail(exc: Exception, code: int = EXIT_INPUT) -> None:
    click.echo(f"error: {exc}", err=True)
    sys.exit(code)


class _Group(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except InputError as exc:
            _fail(exc, EXIT_INPUT)
        except AncflexError as exc:        # ConvergenceError, SingularSystemError, ...
            _fail(exc, EXIT_NUMERICAL)
        except (click.exceptions.Exit, click.ClickException, click.Abort, SystemExit):
            raise
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(130)
        except MemoryError:
            _fail(MemoryError("out of memory: use a coarser mesh or a shorter run (results "
                              "written so far are kept)"), EXIT_NUMERICAL)
        except Exception as exc:
            import os
            import traceback
            if os.environ.get("ANCFLEX_DEBUG"):
                traceback.print_exc()
            click.echo(f"internal error: {type(exc).__name__}: {exc}\nThis is a bug in ancflex, "
                       "not in your input; please report it with the command and the scenario "
                       "(set ANCFLEX_DEBUG=1 for the traceback).", err=True)
            sys.exit(EXIT_INTERNAL)


def _with_set(fn):
    """The shared ``--set KEY=VALUE`` option (repeatable): scenario overrides, validated like
    the file (:mod:`ancflex.scenarios.overrides`); passed to the command as ``overrides``."""
    return click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                        help="Override a scenario key, e.g. --set materials.soft.E=1.2e5 "
                             "--set 'bodies[0].mesh=[4,4]' (TOML values; repeatable).")(fn)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ancflex")
@click.option("--insist", is_flag=True,
              help="Build models even when their memory estimate exceeds the free memory.")
def main(insist: bool = False) -> None:
    """ancflex: extremely flexible multibody systems (ANCF + Craig-Bampton reduction).

    Every command takes a scenario TOML file; `ancflex check FILE` validates one.
    `ancflex info/plot/export` read a results file. Exit codes: 0 success, 1 numerical
    failure (results so far are kept), 2 bad input, 3 internal error.
    """
    import warnings
    _default_show = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        # ancflex's own warnings are messages to the user, not code locations
        if issubclass(category, AncflexWarning):
            click.echo(f"warning: {message}", err=True)
        else:
            _default_show(message, category, filename, lineno, file, line)
    warnings.showwarning = show
    if insist:
        import os

        from .scenarios.memory import INSIST_ENV
        os.environ[INSIST_ENV] = "1"


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@_with_set
def check(scenario: str, overrides: tuple[str, ...] = ()) -> None:
    """Validate SCENARIO and print a summary of the model it builds."""
    from .scenarios import build_model, build_run, build_system, load_scenario
    from .scenarios.reduction import describe
    sc = load_scenario(scenario, overrides)
    # with a [dynamics] table, also build latches, drives, drag and their events
    if sc.sections.get("dynamics"):
        r = build_run(sc, controlled_ok=True)      # robot scenarios: validated, run by reproduce
        model, system = r.model, r.system
    else:
        model = build_model(sc)
        system = build_system(sc, model)
    model.finalize()
    nb = len(model.bodies)
    click.echo(f"{sc.name}: {nb} {'body' if nb == 1 else 'bodies'}, {model.ndof} coordinates, "
               f"{model.n_constraints()} constraint equations, "
               f"{sum(g.family.nel for g in model.groups)} elements: OK")
    if system is not model:
        click.echo(f"reduced model: {describe(system)}: OK")


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--n", "n_modes", type=click.IntRange(min=1), default=None,
              help="Number of modes, >= 1 (default: [modal] n_modes).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Write modes.json and modes.h5 here.")
@_with_set
def modes(scenario: str, n_modes: int | None, as_json: bool, out: str | None,
          overrides: tuple[str, ...] = ()) -> None:
    """Linear modal analysis about the reference state."""
    from .scenarios import build_model, build_system, load_scenario
    from .scenarios.reduction import describe
    from .solvers import modal_analysis
    from .solvers.modal import ModalResult
    sc = load_scenario(scenario, overrides)
    model = build_model(sc)
    system = build_system(sc, model)
    res = modal_analysis(system, n_modes if n_modes is not None else sc.modal["n_modes"])
    extra = {}
    if system is not model:     # mode shapes and state in full coordinates
        res = ModalResult(res.omega, system.expand(res.modes.T).T, system.expand(res.q))
        extra = {"reduced_ndof": system.ndof}
    if out:
        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        res.save(d / "modes.json")
        res.save(d / "modes.h5")
    if as_json:
        click.echo(json.dumps({"scenario": sc.name, "ndof": model.ndof, **extra, **res.to_dict()},
                              indent=1))
    else:
        click.echo(f"{sc.name}: {model.ndof} coordinates"
                   + (f"; reduced model: {describe(system)}" if extra else ""))
        click.echo(f"{'mode':>4} {'f [Hz]':>14} {'omega [rad/s]':>14}")
        for i, (f, w) in enumerate(zip(res.frequencies, res.omega), 1):
            click.echo(f"{i:>4} {f:14.6g} {w:14.6g}")


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Directory for static.json and static.h5 (default: no files).")
@_with_set
def static(scenario: str, out: str | None, overrides: tuple[str, ...] = ()) -> None:
    """Nonlinear static equilibrium (Newton with load steps)."""
    import dataclasses

    from .scenarios import build_model, build_system, load_scenario
    from .scenarios.reduction import describe
    from .solvers import solve_static
    sc = load_scenario(scenario, overrides)
    model = build_model(sc)
    system = build_system(sc, model)
    res = solve_static(system, n_steps=sc.static["n_steps"], tol=sc.static["tol"])
    if system is not model:     # the load path in full coordinates
        click.echo(f"{sc.name}: {model.ndof} coordinates; reduced model: {describe(system)}")
        res = dataclasses.replace(res, q=system.expand(res.q))
    q0, _ = model.initial_state()
    disp = model.node_positions(res.q_final) - model.node_positions(q0)
    k = int(np.argmax(np.linalg.norm(disp, axis=1)))
    click.echo(f"{sc.name}: converged in {len(res.iterations) - 1} load steps, "
               f"{sum(res.iterations)} Newton iterations")
    click.echo(f"largest displacement {np.linalg.norm(disp[k]):.6g} m at node {k}: {np.round(disp[k], 6).tolist()}")
    if out:
        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        res.save(d / "static.json")
        res.save(d / "static.h5")
        click.echo(f"wrote {d / 'static.json'} and {d / 'static.h5'}")


class _Resumed:
    """A system whose initial state is given (the last row of an unfinished results file);
    everything else is the wrapped system's."""

    def __init__(self, system, q0, v0):
        self._system, self._q0, self._v0 = system, np.asarray(q0, float), np.asarray(v0, float)

    def initial_state(self):
        return self._q0.copy(), self._v0.copy()

    def __getattr__(self, name):
        return getattr(self._system, name)


def _clear_old_output(d: Path) -> None:
    """An --out directory reused: say so, and remove the earlier run's VTK frames (a shorter
    run would otherwise leave stale frames that ParaView shows as part of it)."""
    old = sorted((d / "vtk").glob("*.vtu")) + sorted((d / "vtk").glob("*.pvd"))
    if (d / "results.h5").exists() or old:
        click.echo(f"note: {d} holds an earlier run: its results.h5 is replaced"
                   + (f" and its {len(old)} VTK files removed" if old else ""))
        for p in old:
            p.unlink()


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False), required=False)
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default: ./<scenario name>_run): results.h5 and vtk/.")
@click.option("--vtk-every", type=click.IntRange(min=0), default=None,
              help="Write every N-th step to DIR/vtk/step_XXXX.vtu (0: no VTK; default: about "
                   "100 frames).")
@click.option("--progress/--no-progress", default=None,
              help="Progress bar (default: [dynamics] progress; a plain line every few seconds "
                   "when stderr is not a terminal).")
@click.option("--resume", "resume", type=click.Path(file_okay=False, exists=True), default=None,
              help="Continue the unfinished run in this directory from its last written step "
                   "(the scenario and its --set overrides are read from its results.h5).")
@_with_set
def run(scenario: str | None, out: str | None, vtk_every: int | None, progress: bool | None,
        resume: str | None, overrides: tuple[str, ...] = ()) -> None:
    """Time integration of SCENARIO ([dynamics] table); results written as the run goes."""
    from .integrate import simulate
    from .io.export import EveryNth, Tee, VTKWriter
    from .io.results import ResultsWriter
    from .scenarios import build_run, load_scenario, load_scenario_text
    from .scenarios.reduction import describe
    prior = None
    if resume is not None:
        from .io.inspect import open_results
        d = Path(resume)
        prior = open_results(d / "results.h5")
        if prior.attrs.get("complete"):
            click.echo(f"{d / 'results.h5'} is complete (t = {prior.t[-1]:.9g} s): nothing to "
                       "resume")
            return
        if overrides:
            raise click.UsageError("--set does not apply with --resume: the run continues with "
                                   "the overrides it was started with")
        if "sweep_run" in prior.attrs:
            raise InputError(f"{d} is a run of a sweep: resume the sweep instead "
                             "(`ancflex sweep SCENARIO --out DIR --resume`)")
        overrides = tuple(json.loads(prior.attrs.get("overrides", "[]")))
        if scenario is not None:
            sc = load_scenario(scenario, overrides)
        elif "scenario_text" in prior.attrs:
            sc = load_scenario_text(str(prior.attrs["scenario_text"]),
                                    prior.attrs.get("scenario", "results.h5"), overrides)
        else:
            raise InputError(f"{d / 'results.h5'} does not store its scenario: give the "
                             "SCENARIO file too")
        if prior.events:
            raise InputError(f"{d / 'results.h5'} has {len(prior.events)} events before "
                             f"t = {prior.t[-1]:.6g} s; resuming across events (latches, drives "
                             "switched) is not supported: run it again")
        if len(prior.t) == 0:
            raise InputError(f"{d / 'results.h5'} holds no step: run it again")
    elif scenario is None:
        raise click.UsageError("give a SCENARIO file (or --resume DIR)")
    else:
        sc = load_scenario(scenario, overrides)
        d = Path(out) if out else Path(f"{Path(scenario).stem}_run")
    r = build_run(sc)
    system = r.system          # the reduced model with a [reduction] table, else r.model
    reduced = system is not r.model
    from .scenarios.reduction import make_adaptive
    adaptive = make_adaptive(sc, system) if reduced else None
    if adaptive is not None:
        if prior is not None:
            raise InputError("--resume is not supported for a run with [reduction] adapt (the "
                             "basis changed during the run): run it again")
        d = Path(out) if out else Path(f"{Path(scenario).stem}_run")
        _run_adaptive(sc, r, system, adaptive, d, vtk_every, progress)
        return
    t_span = r.t_span
    if prior is not None:
        from .io.results import read_results
        cur = read_results(d / "results.h5", coordinates="reduced") if reduced else prior
        if cur.q.shape[1] != system.ndof:
            raise InputError(f"{d / 'results.h5'} has {cur.q.shape[1]} coordinates, the "
                             f"scenario's model {system.ndof}: not the same run")
        system = _Resumed(system, cur.q[-1], cur.v[-1])
        t_span = (float(prior.t[-1]), r.t_span[1])
        vtk_every = 0
        click.echo(f"resuming {d / 'results.h5'} at t = {t_span[0]:.9g} s ({len(prior.t)} steps "
                   "kept; accelerations restarted consistently; no VTK frames)")
    d.mkdir(parents=True, exist_ok=True)
    if prior is None:
        _clear_old_output(d)
    n_nominal = (t_span[1] - t_span[0]) / r.h
    if vtk_every is None:
        vtk_every = max(1, round(n_nominal / 100))
    if progress is None:        # simulate: a bar on a terminal, else a plain line now and then
        progress = None if r.progress else False
    # results.h5 in full coordinates (reduced ones under /reduced); VTK of the full state
    h5 = ResultsWriter(d / "results.h5", reduced=system if reduced else None, model=r.model,
                       scenario_text=sc.text, append=prior is not None)
    writer = Tee(h5 if r.output == 1 else EveryNth(h5, r.output),
                 VTKWriter(system, d / "vtk", every=vtk_every) if vtk_every else None)
    click.echo(f"{sc.name}: {r.model.ndof} coordinates, {r.model.n_constraints()} constraint "
               f"equations, t = {t_span[0]:g} .. {t_span[1]:g} s, h = {r.h:g} s "
               f"(about {n_nominal:.0f} steps), rho_inf = {r.options['rho_inf']:g}")
    if reduced:
        click.echo(f"reduced model: {describe(system)}")
    meta = {"scenario": str(scenario or prior.attrs.get("scenario", "")), "name": sc.name,
            "overrides": json.dumps(list(overrides))}
    if reduced:
        meta["reduction"] = describe(system)
    options = dict(r.options)
    if prior is not None:
        options["start"] = "consistent"
    from .scenarios.reduction import make_indicator
    indicator = make_indicator(sc, system)          # issue 8: error estimate of a reduced run
    try:
        sol = simulate(system, t_span, r.h, events=r.events, writer=writer, progress=progress,
                       throw=False, metadata=meta, observers=[indicator] if indicator else (),
                       **options)
    finally:
        h5.close()
    if indicator is not None:
        indicator.write(d / "results.h5")
        click.echo(indicator.summary())
    _report_run(sol, system, r, d, h5, writer, vtk_every, reduced)


def _run_adaptive(sc, r, system, adaptive, d: Path, vtk_every, progress) -> None:
    """``ancflex run`` of a scenario with ``[reduction] adapt``: the basis changes during the
    run, so results.h5 holds full coordinates only (no /reduced) plus /reduction/adaptations."""
    from .io.export import EveryNth, Tee, VTKWriter
    from .io.results import ResultsWriter
    from .reduction.adaptive import simulate_adaptive, write_adaptations
    from .scenarios.reduction import ScenarioError, describe, make_indicator
    if r.events:
        raise ScenarioError("reduction.adapt", "latches and drives ([[latches]], [[drives]]) are "
                            "not supported with an adaptive basis yet; remove adapt or the events")
    d.mkdir(parents=True, exist_ok=True)
    _clear_old_output(d)
    n_nominal = (r.t_span[1] - r.t_span[0]) / r.h
    if vtk_every is None:
        vtk_every = max(1, round(n_nominal / 100))
    h5 = ResultsWriter(d / "results.h5", model=r.model, scenario_text=sc.text)
    writer = Tee(h5 if r.output == 1 else EveryNth(h5, r.output),
                 VTKWriter(r.model, d / "vtk", every=vtk_every) if vtk_every else None)
    click.echo(f"{sc.name}: {r.model.ndof} coordinates, {r.model.n_constraints()} constraint "
               f"equations, t = {r.t_span[0]:g} .. {r.t_span[1]:g} s, h = {r.h:g} s "
               f"(about {n_nominal:.0f} steps), rho_inf = {r.options['rho_inf']:g}")
    click.echo(f"reduced model: {describe(system)}")
    click.echo(adaptive.describe())
    meta = {"scenario": str(sc.path or ""), "name": sc.name, "reduction": describe(system)}
    indicator = make_indicator(sc, system)
    options = {k: v for k, v in r.options.items() if k not in ("method",)}
    try:
        sol = simulate_adaptive(system, r.t_span, r.h, adaptive, writer=writer,
                                observers=[indicator] if indicator else (), metadata=meta, **options)
    finally:
        h5.close()
    write_adaptations(d / "results.h5", sol, adaptive)
    if indicator is not None:
        indicator.write(d / "results.h5")
        click.echo(indicator.summary())
    st = sol.stats
    added = sum(a.n_added for a in sol.adaptations)
    removed = sum(a.n_removed for a in sol.adaptations)
    click.echo(f"steps {st['n_steps']}, Newton iterations {st['n_newton']}, wall time {sol.wall:.3g} s "
               f"(of which adaptations {sol.adapt_wall:.3g} s)")
    click.echo(f"basis adaptations {len(sol.adaptations)}: {added} directions added, {removed} "
               f"removed, {st['n_full_residuals']} full residuals; final basis "
               f"{sol.reduced.ndof} coordinates (written to /reduction/adaptations)")
    click.echo(f"wrote {d / 'results.h5'} ({h5.n} steps, full coordinates)")
    if not sol.success:
        click.echo(f"error: integration failed: {sol.message}", err=True)
        sys.exit(EXIT_NUMERICAL)


def _report_run(sol, system, r, d: Path, h5, writer, vtk_every: int, reduced: bool) -> None:
    st = sol.stats
    M = system.mass()
    kinetic = 0.5 * np.einsum("ij,ij->i", sol.v, (M @ sol.v.T).T)
    scale = max(float(np.max(kinetic)), 1e-300)
    click.echo(f"steps {st['n_steps']} (rejected {st['n_rejected']}, smallest step "
               f"{st['min_step_used']:.3g} s), Newton iterations {st['n_newton']}, tangents "
               f"{st['n_jac']}, factorisations {st['n_factorizations']}, wall time "
               f"{st['wall_time']:.3g} s for {sol.t[-1] - sol.t[0]:.3g} s simulated "
               f"({st['wall_time'] / max(sol.t[-1] - sol.t[0], 1e-300):.3g} s of wall time per simulated second)")
    if sol.energy is not None and len(sol.energy) > 1:
        drift = float(np.max(np.abs(sol.energy - sol.energy[0])))
        click.echo(f"energy drift max|E - E0| = {drift:.3e} J ({drift / scale:.2e} of the largest "
                   f"kinetic energy {scale:.4g} J)")
        gain = float(np.max(sol.energy - sol.energy[0]))
        undriven = (not sol.events and not r.drives
                    and all(ld.conservative for ld in r.model.loads))
        if undriven and gain > ENERGY_WARN * scale:
            click.echo(f"warning: the energy grew by {gain / scale:.1%} of the largest kinetic "
                       "energy although nothing does work on the system: the step is too long "
                       "for this motion (try h / 4) or the run is unstable", err=True)
    click.echo(f"max constraint residual {st['max_constraint_residual']:.3e}, events "
               f"{len(sol.events)}")
    for ev in sol.events:
        click.echo(f"  {ev.name}: t = {ev.t:.9g} s ({ev.kind}), constraints "
                   f"{ev.n_constraints_before} -> {ev.n_constraints_after}")
    if reduced:
        click.echo(f"DOF: full model {r.model.ndof}, reduced model {system.ndof} "
                   f"(results.h5 holds the expanded full coordinates, the reduced ones under "
                   f"/reduced)")
    click.echo(f"wrote {d / 'results.h5'} ({h5.n} steps)"
               + (f" and {len(writer.writers[-1].files)} VTK files in {d / 'vtk'}" if vtk_every else ""))
    if not sol.success:
        click.echo(f"error: integration failed: {sol.message}", err=True)
        click.echo(f"{d / 'results.h5'} keeps the steps done (up to t = {sol.t[-1]:.9g} s)",
                   err=True)
        sys.exit(EXIT_NUMERICAL)


#: warn when an undriven run's energy grows by more than this fraction of its kinetic energy
ENERGY_WARN = 0.05


@main.command()
@click.argument("results", type=click.Path())
def info(results: str) -> None:
    """What a results file holds: status, times, model, node sets, units, events."""
    from .io.inspect import describe
    click.echo(describe(results))


@main.command()
@click.argument("results", type=click.Path())
@click.option("--node", "nodes", multiple=True,
              help="Node set (corner_11), BODY.SET or node number; repeat for several.")
@click.option("--what", "quantity", type=click.Choice(["position", "velocity", "acceleration",
                                                       "energy"]), default="position",
              show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="PNG file (default: next to RESULTS, named after the node and quantity).")
def plot(results: str, nodes: tuple[str, ...], quantity: str, out: str | None) -> None:
    """Plot a node's position, velocity or acceleration (or the energy) against time."""
    from .io.inspect import plot as plot_results
    base = Path(results)
    base = base if base.is_dir() else base.parent
    tag = "energy" if quantity == "energy" else f"{'_'.join(nodes) or 'node'}_{quantity}"
    path = plot_results(results, list(nodes), quantity, out or base / f"{tag}.png")
    click.echo(f"wrote {path}")


@main.command()
@click.argument("results", type=click.Path())
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
              help="CSV file to write: t, energy and the nodes' components, one row per step.")
@click.option("--vtk", "vtk_dir", type=click.Path(file_okay=False), default=None,
              help="Directory for ParaView files (step_XXXX.vtu, results.pvd); the model is "
                   "rebuilt from the scenario stored in RESULTS.")
@click.option("--every", type=click.IntRange(min=1), default=1, show_default=True,
              help="With --vtk: every N-th step.")
@click.option("--node", "nodes", multiple=True,
              help="Node set (corner_11), BODY.SET or node number; repeat for several.")
@click.option("--what", "quantity", type=click.Choice(["position", "velocity", "acceleration"]),
              default="position", show_default=True)
def export(results: str, csv_path: str | None, vtk_dir: str | None, every: int,
           nodes: tuple[str, ...], quantity: str) -> None:
    """Export a results file: probes to CSV (spreadsheets, pandas, gnuplot), shapes to VTK."""
    from .io.inspect import export_csv, export_vtk
    if csv_path is None and vtk_dir is None:
        raise click.UsageError("give --csv FILE and/or --vtk DIR")
    if csv_path is not None:
        click.echo(f"wrote {export_csv(results, csv_path, list(nodes), quantity)}")
    if vtk_dir is not None:
        pvd, n = export_vtk(results, vtk_dir, every)
        click.echo(f"wrote {n} VTK files and {pvd} (open it in ParaView)")


def _register() -> None:
    from .reproduce.command import reproduce
    from .sweep.command import sweep
    main.add_command(reproduce)
    main.add_command(sweep)


_register()
