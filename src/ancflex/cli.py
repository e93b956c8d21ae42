"""The ``ancflex`` command line.  Thin: parse, call the library, write results, map errors."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import click
import numpy as np

from .errors import AncflexError


def _fail(exc: Exception) -> None:
    click.echo(f"error: {exc}", err=True)
    sys.exit(2)


class _Group(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except AncflexError as exc:
            _fail(exc)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ancflex")
def main() -> None:
    """ancflex: extremely flexible multibody systems (ANCF + Craig-Bampton reduction).

    Every command takes a scenario TOML file; `ancflex check FILE` validates one.
    """


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
def check(scenario: str) -> None:
    """Validate SCENARIO and print a summary of the model it builds."""
    from .scenarios import build_model, build_run, build_system, load_scenario
    from .scenarios.reduction import describe
    sc = load_scenario(scenario)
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
@click.option("--n", "n_modes", type=int, default=None, help="Number of modes (default: [modal] n_modes).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Write modes.json and modes.h5 here.")
def modes(scenario: str, n_modes: int | None, as_json: bool, out: str | None) -> None:
    """Linear modal analysis about the reference state."""
    from .scenarios import build_model, build_system, load_scenario
    from .scenarios.reduction import describe
    from .solvers import modal_analysis
    from .solvers.modal import ModalResult
    sc = load_scenario(scenario)
    model = build_model(sc)
    system = build_system(sc, model)
    res = modal_analysis(system, n_modes or sc.modal["n_modes"])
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
def static(scenario: str, out: str | None) -> None:
    """Nonlinear static equilibrium (Newton with load steps)."""
    import dataclasses

    from .scenarios import build_model, build_system, load_scenario
    from .scenarios.reduction import describe
    from .solvers import solve_static
    sc = load_scenario(scenario)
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


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default: ./<scenario name>_run): results.h5 and vtk/.")
@click.option("--vtk-every", type=int, default=None,
              help="Write every N-th step to DIR/vtk/step_XXXX.vtu (0: no VTK; default: about "
                   "100 frames).")
@click.option("--progress/--no-progress", default=None,
              help="Progress bar (default: [dynamics] progress, when stderr is a terminal).")
def run(scenario: str, out: str | None, vtk_every: int | None, progress: bool | None) -> None:
    """Time integration of SCENARIO ([dynamics] table); results written as the run goes."""
    from .integrate import simulate
    from .io.export import EveryNth, Tee, VTKWriter
    from .io.results import ResultsWriter
    from .scenarios import build_run, load_scenario
    from .scenarios.reduction import describe
    sc = load_scenario(scenario)
    r = build_run(sc)
    system = r.system          # the reduced model with a [reduction] table, else r.model
    reduced = system is not r.model
    d = Path(out) if out else Path(f"{Path(scenario).stem}_run")
    d.mkdir(parents=True, exist_ok=True)
    n_nominal = (r.t_span[1] - r.t_span[0]) / r.h
    if vtk_every is None:
        vtk_every = max(1, round(n_nominal / 100))
    if vtk_every < 0:
        raise click.BadParameter("must be >= 0", param_hint="--vtk-every")
    if progress is None:
        progress = r.progress and sys.stderr.isatty()
    # results.h5 in full coordinates (reduced ones under /reduced); VTK of the full state
    h5 = ResultsWriter(d / "results.h5", reduced=system if reduced else None)
    writer = Tee(h5 if r.output == 1 else EveryNth(h5, r.output),
                 VTKWriter(system, d / "vtk", every=vtk_every) if vtk_every else None)
    click.echo(f"{sc.name}: {r.model.ndof} coordinates, {r.model.n_constraints()} constraint "
               f"equations, t = {r.t_span[0]:g} .. {r.t_span[1]:g} s, h = {r.h:g} s "
               f"(about {n_nominal:.0f} steps), rho_inf = {r.options['rho_inf']:g}")
    if reduced:
        click.echo(f"reduced model: {describe(system)}")
    meta = {"scenario": str(scenario), "name": sc.name}
    if reduced:
        meta["reduction"] = describe(system)
    try:
        sol = simulate(system, r.t_span, r.h, events=r.events, writer=writer, progress=progress,
                       throw=False, metadata=meta, **r.options)
    finally:
        h5.close()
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
        sys.exit(1)


def _register() -> None:
    from .reproduce.command import reproduce
    main.add_command(reproduce)


_register()
