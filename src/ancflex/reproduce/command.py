"""``ancflex reproduce NAME``: the click command (registered by :mod:`ancflex.cli`)."""
from __future__ import annotations

import click

from . import EXAMPLES, get

_HELP = ("Reproduce one of the seed's examples with figures, results files and a JSON summary. "
         "NAME: " + "; ".join(f"{k}: {v[2]}" for k, v in sorted(EXAMPLES.items())) + ".")


#: tables an example's --scenario must have (the example reads them)
REQUIRED_TABLES = {"net": ("rigid_bodies", "contacts"), "falling-plate": ("dynamics",)}


def _check_example_scenario(name: str, scenario: str) -> None:
    """A --scenario of another example fails early, naming what is missing."""
    from ..errors import ScenarioError
    from ..scenarios import load_scenario
    sc = load_scenario(scenario)
    for table in REQUIRED_TABLES.get(name, ()):
        if not sc.sections.get(table):
            brackets = "[[{}]]" if table in ("rigid_bodies", "contacts") else "[{}]"
            raise ScenarioError(table, f"{scenario} is not a '{name}' scenario: it has no "
                                f"{brackets.format(table)} table (start from the example's own "
                                f"file: `ancflex reproduce {name}` without --scenario uses it)")


@click.command(help=_HELP)
@click.argument("name", type=click.Choice(sorted(EXAMPLES)), metavar="NAME")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default: out/NAME).")
@click.option("--scenario", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Scenario file with the example's parameters (default: the built-in one).")
@click.option("--t-end", type=float, default=None, help="Simulated time [s] (default: the example's).")
@click.option("--quick", is_flag=True, help="Skip the context runs (falling-plate: sensitivity, Gauss "
              "rule, fine mesh; net: the contact-law comparison of case B).")
@click.option("--controller", type=click.Choice(["designed", "heuristic"]), default=None,
              help="flipping-robot: controller designed on the reduced state equation (default) "
                   "or the heuristic self-excitation law.")
@click.option("--compare-reduced", is_flag=True, default=None,
              help="flipping-robot: also run the Craig-Bampton robot in the closed loop and "
                   "compare flips, landing times and positions.")
@click.option("--progress/--no-progress", default=None, help="Progress bars (default: on a terminal).")
def reproduce(name: str, out: str | None, scenario: str | None, t_end: float | None, quick: bool,
              controller: str | None, progress: bool | None, compare_reduced: bool | None = None) -> None:
    fn = get(name)
    if scenario is not None:
        _check_example_scenario(name, scenario)
    mod = __import__(fn.__module__, fromlist=["_"])
    cfg = mod.FallingPlate.from_scenario(scenario) if name == "falling-plate" else None
    if cfg is not None:
        if t_end is not None:
            if not t_end > 0:
                raise click.BadParameter("must be positive", param_hint="--t-end")
            cfg.t_end = t_end
            cfg.snapshot_times = [s for s in cfg.snapshot_times if s <= t_end] or [0.0, t_end]
        if quick:
            cfg.context = False
    if (controller is not None or compare_reduced) and name != "flipping-robot":
        raise click.UsageError("--controller and --compare-reduced apply to flipping-robot only")
    if name == "falling-plate":
        fn(out or f"out/{name}", config=cfg, progress=progress, log=click.echo)
    elif name == "flipping-robot":
        if quick:
            raise click.UsageError("--quick does not apply to flipping-robot")
        rcfg = mod.FlippingRobot.from_scenario(scenario)
        if compare_reduced:
            rcfg.compare_reduced = True
        if controller is not None:
            rcfg.controller = controller
        if t_end is not None:
            if not t_end > 0:
                raise click.BadParameter("must be positive", param_hint="--t-end")
            rcfg.t_end = t_end
        fn(out or f"out/{name}", config=rcfg, progress=progress, log=click.echo)
    elif name == "net":
        if t_end is not None:
            raise click.UsageError("--t-end applies to falling-plate and flipping-robot only")
        # --quick: the scenario's contact law only (no law comparison for case B)
        fn(out or f"out/{name}", progress=progress, log=click.echo, scenario=scenario,
           laws=not quick)
    else:
        if quick or t_end is not None:
            raise click.UsageError("--quick and --t-end apply to falling-plate and flipping-robot only")
        fn(out or f"out/{name}", progress=progress, log=click.echo, scenario=scenario)
