"""``ancflex sweep SCENARIO``: the command-line face of :func:`ancflex.sweep.runner.sweep`."""
from __future__ import annotations

import click

from ..errors import ScenarioError


def _values(text: str, opt: str) -> tuple[str, list]:
    """``KEY=a,b,c`` -> (KEY, [a, b, c]) with TOML values; commas inside [...] stay."""
    from ..scenarios.overrides import _split, parse_value
    try:
        key, rest = _split(text)
    except ScenarioError as exc:
        raise click.BadParameter(f"{text!r}: write KEY=a,b,c", param_hint=opt) from exc
    items, depth, cur, quote = [], 0, "", False
    for ch in rest:
        if ch == '"':
            quote = not quote
        if not quote and ch in "[{":
            depth += 1
        elif not quote and ch in "]}":
            depth -= 1
        if ch == "," and depth == 0 and not quote:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    items.append(cur)
    if not all(s.strip() for s in items):
        raise click.BadParameter(f"{text!r}: an empty value", param_hint=opt)
    return key, [parse_value(s, key) for s in items]


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a scenario key in every run (TOML value; repeatable).")
@click.option("--vary", multiple=True, metavar="KEY=a,b,c",
              help="A grid axis (repeatable: the Cartesian product of all axes).")
@click.option("--zip", "zipped", multiple=True, metavar="KEY=a,b,c",
              help="Zipped lists: run i takes the i-th value of each (one length).")
@click.option("--sample", multiple=True, metavar="KEY=lo,hi",
              help="A Latin-hypercube range (with --samples N, --seed S).")
@click.option("--samples", "n_samples", type=int, default=None, help="Latin-hypercube samples.")
@click.option("--seed", type=int, default=None, help="Seed of the Latin hypercube (default 0).")
@click.option("--log", "log_keys", multiple=True, metavar="KEY",
              help="Sample this --sample key log-uniformly.")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default: [sweep] out, else ./<stem>_sweep).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler (tcp://HOST:8786); default: a local cluster; 'serial': "
                   "in this process.")
@click.option("--workers", "n_workers", type=int, default=None,
              help="Local cluster workers (default: one per core).")
@click.option("--resume", is_flag=True, help="Skip the runs already finished in --out.")
@click.option("--retry-failed", is_flag=True, help="With --resume: rerun failed runs too.")
@click.option("--no-results", is_flag=True, help="Do not write each run's results.h5.")
@click.option("--format", "fmt", type=click.Choice(["auto", "parquet", "csv"]), default="auto",
              help="Summary table format (auto: Parquet when pyarrow is installed).")
@click.option("--progress/--no-progress", default=None, help="Progress bar over runs.")
@click.option("--list", "dry_run", is_flag=True, help="Print the runs' parameters; run nothing.")
def sweep(scenario, overrides, vary, zipped, sample, n_samples, seed, log_keys, out, scheduler,
          n_workers, resume, retry_failed, no_results, fmt, progress, dry_run) -> None:
    """Run SCENARIO many times ([sweep] table and options) on Dask; one summary table."""
    import time

    from . import runner
    grid = dict(_values(v, "--vary") for v in vary)
    zp = dict(_values(v, "--zip") for v in zipped)
    smp = {}
    for s in sample:
        k, vals = _values(s, "--sample")
        if len(vals) != 2:
            raise click.BadParameter(f"{s!r}: write KEY=lo,hi", param_hint="--sample")
        smp[k] = vals
    t0 = time.perf_counter()
    df = runner.sweep(scenario, vary=grid, zip=zp, sample=smp or None, n_samples=n_samples,
                      seed=seed, log=list(log_keys) or None, overrides=list(overrides),
                      out=out, scheduler=scheduler, n_workers=n_workers, resume=resume,
                      retry_failed=retry_failed, progress=progress,
                      results=False if no_results else None, summary_format=fmt,
                      echo=lambda m: click.echo(m, err=True), dry_run=dry_run)
    if dry_run:
        click.echo(df.to_string(index=False))
        click.echo(f"{len(df)} runs")
        return
    counts = df["status"].value_counts().to_dict()
    click.echo(f"{len(df)} runs in {time.perf_counter() - t0:.3g} s: "
               + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    for _, r in df[df["status"].isin(["failed", "error"])].iterrows():
        click.echo(f"  run {r['run']}: {r['status']}: {r['message']}", err=True)
    click.echo(f"wrote {df.attrs['summary']} and {df.attrs['sweep_dir']}/run_NNNN/")
