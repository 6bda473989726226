"""How many seeds a gate needs: the power of ``compare`` to catch an ``F``-fold degradation, and its
false-alarm rate, measured on real runs instead of assumed (docs/compare.md, "How many seeds").

Given many seeds of a suite (one side's runs, e.g. a store that ran the suite with seeds 0..9), each
trial splits the seeds of every (method, scene) at random into a BASE set and a disjoint NEW set, makes
NEW's per-query errors ``factor`` times larger (exactly what ``SCRBENCH_FAULT=degrade:error=F`` does
to a run), and judges NEW against BASE as the gate does. Over the trials: the share in which each
(method, scene) row regressed, and the share in which the gate as a whole failed. ``factor=1`` gives
the false-alarm rate (two sets of random draws of one unchanged method).

Why disjoint seeds: the gate's NEW side is a rerun that, after any code change, draws new random
numbers; its seeds share nothing with the baseline's but the method.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from scrbench.benchmark.results.compare import FAILING, Rule, Side, compare_sides
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.errors import ScrbenchError

#: Columns of ``gate_power``.
COLUMNS = ["method", "scene", "factor", "n_base", "n_new", "trials", "regressed_share", "inconclusive_share",
           "figures_regressed"]


def _scaled(side: Side, run_ids: Sequence[int], factor: float, offset: int) -> tuple[pd.DataFrame, dict]:
    """The runs ``run_ids`` of ``side`` with every error times ``factor`` (figures recomputed), under
    new run ids (``offset`` + i) so that two subsets of one side never share an id."""
    rows, errors = [], {}
    for i, rid in enumerate(run_ids):
        row = side.runs[side.runs["run_id"] == rid].iloc[0].copy()
        q = side.errors[int(rid)].copy()
        if factor != 1.0:
            q["t_err_m"] = q["t_err_m"] * factor
            q["r_err_deg"] = q["r_err_deg"] * factor
            for key, value in summarize(q["t_err_m"].to_numpy(), q["r_err_deg"].to_numpy()).items():
                if key in row.index:
                    row[key] = value
        row["run_id"] = offset + i
        rows.append(row)
        errors[offset + i] = q
    return pd.DataFrame(rows), errors


def gate_power(side: Side, rules: list[Rule], *, n_new: int, n_base: int | None = None, factor: float = 1.5,
               trials: int = 40, level: float = 0.95, n_resamples: int = 1000, seed: int = 0) -> pd.DataFrame:
    """Per (method, scene): the share of ``trials`` random seed splits (``n_base`` BASE seeds, default
    all the others, and ``n_new`` NEW seeds with errors x ``factor``) in which the row regressed or was
    inconclusive, and which figures regressed. A last row (method and scene ``*``) gives the share in
    which the gate failed: any row regressed."""
    groups = side.groups()
    if not groups:
        raise ScrbenchError(f"{side.label}: no runs to measure the gate's power on")
    sizes = {key: len(g) for key, g in groups.items()}
    need = n_new + (n_base or 1)
    short = {k: n for k, n in sizes.items() if n < need}
    if short:
        k, n = next(iter(short.items()))
        raise ScrbenchError(f"{k[0]} @ {k[1]} has {n} seeds; {n_new} NEW and {n_base or 'the other'} BASE seeds "
                            f"need at least {need}")
    rng = np.random.default_rng(seed)
    counts = {key: {"regressed": 0, "inconclusive": 0, "figures": set()} for key in groups}
    failed_trials = 0
    for t in range(trials):
        base_rows, base_err, new_rows, new_err = [], {}, [], {}
        for g in groups.values():
            ids = rng.permutation(g["run_id"].to_numpy())
            new_ids = ids[:n_new]
            base_ids = ids[n_new:] if n_base is None else ids[n_new:n_new + n_base]
            b, be = _scaled(side, base_ids, 1.0, offset=len(base_err) + 1)
            n, ne = _scaled(side, new_ids, factor, offset=len(new_err) + 1)
            base_rows.append(b)
            base_err.update(be)
            new_rows.append(n)
            new_err.update(ne)
        base = Side("base", pd.concat(base_rows, ignore_index=True), {}, base_err)
        new = Side("new", pd.concat(new_rows, ignore_index=True), {}, new_err)
        rows = compare_sides(base, new, rules, level=level, n_resamples=n_resamples, seed=seed + t).rows
        failed_trials += bool(rows["verdict"].isin(FAILING).any())
        for key, g in rows.groupby(["method", "scene"]):
            bad = g[g["verdict"].isin(FAILING)]
            counts[key]["regressed"] += not bad.empty
            counts[key]["inconclusive"] += bad.empty and (g["verdict"] == "inconclusive").any()
            counts[key]["figures"] |= set(bad["figure"])
    n_b = n_base if n_base is not None else min(sizes.values()) - n_new
    out = [{"method": m, "scene": s, "factor": factor, "n_base": n_b, "n_new": n_new, "trials": trials,
            "regressed_share": c["regressed"] / trials, "inconclusive_share": c["inconclusive"] / trials,
            "figures_regressed": ", ".join(sorted(c["figures"]))} for (m, s), c in sorted(counts.items())]
    out.append({"method": "*", "scene": "*", "factor": factor, "n_base": n_b, "n_new": n_new, "trials": trials,
                "regressed_share": failed_trials / trials, "inconclusive_share": np.nan, "figures_regressed": ""})
    return pd.DataFrame(out, columns=COLUMNS)


def seed_spread_table(side: Side, figures: Sequence[str] = ("median_t_cm", "median_r_deg")) -> pd.DataFrame:
    """Per (method, scene, figure): seeds, mean, standard deviation and its ratio to the mean (the
    coefficient of variation, what sets the seeds a gate needs) over the side's runs."""
    from scrbench.benchmark.scoring.bootstrap import seed_spread

    spread = seed_spread(side.runs, list(figures))
    spread["cv"] = spread["std"] / spread["mean"]
    return spread[["method", "scene", "figure", "n_seeds", "mean", "std", "cv", "values"]]
