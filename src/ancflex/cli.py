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
    from .scenarios import build_model, load_scenario
    sc = load_scenario(scenario)
    model = build_model(sc)
    model.finalize()
    click.echo(f"{sc.name}: {len(sc.bodies)} bodies, {model.ndof} coordinates, "
               f"{model.n_constraints()} constraint equations, "
               f"{sum(g.family.nel for g in model.groups)} elements: OK")


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--n", "n_modes", type=int, default=None, help="Number of modes (default: [modal] n_modes).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Write modes.json and modes.h5 here.")
def modes(scenario: str, n_modes: int | None, as_json: bool, out: str | None) -> None:
    """Linear modal analysis about the reference state."""
    from .scenarios import build_model, load_scenario
    from .solvers import modal_analysis
    sc = load_scenario(scenario)
    model = build_model(sc)
    res = modal_analysis(model, n_modes or sc.modal["n_modes"])
    if out:
        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        res.save(d / "modes.json")
        res.save(d / "modes.h5")
    if as_json:
        click.echo(json.dumps({"scenario": sc.name, "ndof": model.ndof, **res.to_dict()}, indent=1))
    else:
        click.echo(f"{sc.name}: {model.ndof} coordinates")
        click.echo(f"{'mode':>4} {'f [Hz]':>14} {'omega [rad/s]':>14}")
        for i, (f, w) in enumerate(zip(res.frequencies, res.omega), 1):
            click.echo(f"{i:>4} {f:14.6g} {w:14.6g}")


@main.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Directory for static.json and static.h5 (default: no files).")
def static(scenario: str, out: str | None) -> None:
    """Nonlinear static equilibrium (Newton with load steps)."""
    from .scenarios import build_model, load_scenario
    from .solvers import solve_static
    sc = load_scenario(scenario)
    model = build_model(sc)
    res = solve_static(model, n_steps=sc.static["n_steps"], tol=sc.static["tol"])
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
