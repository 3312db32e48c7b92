"""The leaderboard: ``docs/benchmark.md`` and its PNGs from the committed results of each tier's runs.

Inputs are what :func:`publish` copies out of a run directory (``runs/<tier>/<entry>_s<seed>/``: benchmark.json,
eval_fresh/result.json, config.yaml, overrides.yaml, the ``eval`` and ``time`` scalars), so the report is
regenerated from the repository alone. Per tier, for each entry (a ``conf/algo`` option: an algorithm or a variant):

- the final fresh success over seeds: IQM with a 95% stratified-bootstrap interval (rliable's protocol, Agarwal et
  al. 2021: resample the seeds of each tier, 2,000 resamples, percentile interval), the mean, each seed, the pooled
  Wilson interval of all fresh episodes;
- the probability that the first entry beats each other one (P(X > Y) over seed pairs, ties counting half, with its
  stratified-bootstrap interval);
- sample-efficiency curves (IQM of the periodic evaluations over seeds with bootstrap bands) and the attempts each
  run took to reach the tier's threshold (first periodic evaluation at or above it);
- per-drug success and failure reasons (pooled over seeds), mis-picks (dispensed and caught);
- wall-clock and attempts/s per run.

Runs of a tier whose recorded protocol differs from the others (another budget, other evaluation seeds) are listed
and left out, never mixed in. An aggregate over tiers (IQM of every tier's seeds, stratified) covers the entries run
on every tier that has runs.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import yaml

from pharmapick.benchmark.protocol import changes_the_run, tier_description, tier_names
from pharmapick.resources import config_dir
from pharmapick.stats import (
    RESAMPLES,
    iqm,
    iqm_difference,
    poi_interval,
    probability_of_improvement,
    stratified_bootstrap,
    wilson_interval,
)

SCALAR_DIRS = ("eval", "time")
MIN_SEEDS = 5
"""Seeds an entry needs before the report ranks it against others."""
MAX_BATCH = 64
"""Attempts a run may train past its budget (its last collection batch)."""
FOCUS = ("self_ddpg", "self_ddpg_tuned")
"""The paper's method (as shipped, and as tuned for the benchmark): each tier's table of it against every other
entry, where it has runs."""


# ----------------------------------------------------------------------------------------------------- publishing
def publish(out_dir: Path, runs_root: Path) -> list[Path]:
    """Copy every finished run under ``out_dir`` (one with benchmark.json and eval_fresh/result.json) to
    ``runs_root/<tier>/<entry>_s<seed>`` (replacing an earlier copy whole); returns the copies."""
    copied = []
    for record_path in sorted(Path(out_dir).glob("**/benchmark.json")):
        run = record_path.parent
        if not (run / "eval_fresh" / "result.json").is_file():
            continue
        record = json.loads(record_path.read_text())
        dest = Path(runs_root) / record["tier"] / f"{record['entry']}_s{record['seed']}"
        tmp = dest.with_name(dest.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / "eval_fresh").mkdir(parents=True)
        for name in ("benchmark.json", "config.yaml", "overrides.yaml"):
            if (run / name).is_file():
                shutil.copy2(run / name, tmp / name)
        result = json.loads((run / "eval_fresh" / "result.json").read_text())
        result["checkpoint"] = Path(result["checkpoint"]).name  # this machine's path means nothing elsewhere
        result.pop("mcap", None)
        (tmp / "eval_fresh" / "result.json").write_text(json.dumps(result, indent=2))
        for sub in SCALAR_DIRS:
            for csv_path in run.glob(f"logs/**/scalars/{sub}/*.csv"):
                target = tmp / "scalars" / sub / csv_path.name
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(csv_path, target)
        shutil.rmtree(dest, ignore_errors=True)
        tmp.replace(dest)
        copied.append(dest)
    return copied


# -------------------------------------------------------------------------------------------------------- loading
def _scalar(run: Path, sub: str, name: str) -> dict[int, float]:
    path = run / "scalars" / sub / f"{name}.csv"
    if not path.is_file():
        return {}
    with open(path) as f:
        return {int(row[0]): float(row[1]) for row in csv.reader(f) if len(row) == 2}


def load_runs(runs_root: Path) -> dict[str, list[dict]]:
    """Every published run, by tier: its entry, seed, protocol, fresh result, curve and times."""
    tiers: dict[str, list[dict]] = defaultdict(list)
    for record_path in sorted(Path(runs_root).glob("*/*/benchmark.json")):
        run = record_path.parent
        try:
            record = json.loads(record_path.read_text())
            fresh = json.loads((run / "eval_fresh" / "result.json").read_text())
            overrides = (
                yaml.safe_load((run / "overrides.yaml").read_text()) if (run / "overrides.yaml").is_file() else []
            )
            config = yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").is_file() else {}
            tier, entry, seed, proto = record["tier"], record["entry"], int(record["seed"]), record["protocol"]
        except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as err:
            raise ValueError(f"{run} is not a readable benchmark run ({type(err).__name__}: {err})") from None
        rates = [v for _, v in sorted(_scalar(run, "time", "run_attempts_per_s").items()) if v > 0]
        step = re.search(r"step-(\d+)", str(fresh.get("checkpoint", "")))
        tiers[tier].append(
            {
                "dir": run,
                "entry": entry,
                "seed": seed,
                "protocol": proto,
                "changed_by": [o for o in overrides or [] if changes_the_run(str(o))],
                "acts_with": _acts_with(config.get("algo", {})),
                "fresh": fresh,
                "curve": _scalar(run, "eval", "success_rate"),
                "train_wall_s": record.get("train_wall_s"),
                "attempts": int(step.group(1)) if step else None,  # what the evaluated checkpoint was trained for
                # the last launch that trained (a finished run launched again logs 0 attempts/s)
                "attempts_per_s": rates[-1] if rates else None,
            }
        )
    return dict(tiers)


def _acts_with(algo: dict) -> str:
    """The networks an entry acts with at evaluation (online, or target: the Polyak averages), from its config."""
    try:
        from pharmapick.agents import algorithm

        return algorithm(algo["name"]).config_class.resolve_eval_networks(algo.get("eval_networks"))
    except (KeyError, ValueError, TypeError):
        return "?"


def _trained_as_planned(run: dict) -> bool:
    """The evaluated checkpoint was trained for the protocol's budget (up to one collection batch more): a run
    directory that held a longer run's checkpoints resumes past the budget and must not enter the tables."""
    budget, attempts = run["protocol"]["total_attempts"], run["attempts"]
    return attempts is None or budget <= attempts < budget + MAX_BATCH


def _split_protocols(runs: list[dict]) -> tuple[list[dict], list[tuple[dict, str]]]:
    """The runs that share the tier's most common protocol, were trained for its budget and carry no override that
    changes what they measure; and the others with why (left out of the tables, by name)."""
    left_out = []
    for r in runs:
        if not _trained_as_planned(r):
            left_out.append((r, f"trained {r['attempts']} attempts"))
        elif r["changed_by"]:
            left_out.append((r, f"overrides {', '.join(map(str, r['changed_by']))}"))
    kept = [r for r in runs if all(r is not o for o, _ in left_out)]
    if kept:
        key = [json.dumps(r["protocol"], sort_keys=True) for r in kept]
        common = Counter(key).most_common(1)[0][0]
        left_out += [(r, "another protocol") for r, k in zip(kept, key, strict=True) if k != common]
        kept = [r for r, k in zip(kept, key, strict=True) if k == common]
    return kept, left_out


# ------------------------------------------------------------------------------------------------ the comparisons
def focus_rows(summary: dict, focus: str = FOCUS[0]) -> list[dict]:
    """``focus`` (default self_ddpg, the paper's method) against every other entry of a tier: the IQM difference and
    P(focus > entry), each with its interval, and the verdict they give (ahead, behind, not separated)."""
    rows = summary["rows"]
    if focus not in rows or len(rows[focus]["seeds"]) < MIN_SEEDS:
        return []
    out = []
    for e in summary["order"]:
        if e == focus or len(rows[e]["seeds"]) < MIN_SEEDS:
            continue
        diff = iqm_difference(rows[focus]["finals"], rows[e]["finals"])
        poi = (
            probability_of_improvement(rows[focus]["finals"], rows[e]["finals"]),
            *poi_interval(rows[focus]["finals"], rows[e]["finals"]),
        )
        verdict = "ahead" if diff[1] > 0 else "behind" if diff[2] < 0 else "not separated"
        out.append({"entry": e, "difference": diff, "poi": poi, "verdict": verdict})
    return out


def summarise_entry(runs: list[dict], threshold: float) -> dict:
    """One entry's row on one tier."""
    runs = sorted(runs, key=lambda r: r["seed"])
    finals = np.array([r["fresh"]["success_rate"] for r in runs])
    n = sum(r["fresh"]["episodes"] for r in runs)
    k = sum(round(r["fresh"]["success_rate"] * r["fresh"]["episodes"]) for r in runs)
    drugs: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    reasons: Counter = Counter()
    for r in runs:
        for name, row in r["fresh"].get("per_drug", {}).items():
            drugs[name][0] += row["successes"]
            drugs[name][1] += row["episodes"]
        reasons.update({k_: v for k_, v in r["fresh"].get("reasons", {}).items() if k_ != "success"})
    steps = sorted(set.intersection(*(set(r["curve"]) for r in runs))) if runs else []
    curve = {s: np.array([r["curve"][s] for r in runs]) for s in steps}
    to_threshold = [next((s for s in sorted(r["curve"]) if r["curve"][s] >= threshold), None) for r in runs]
    reached = [s for s in to_threshold if s is not None]
    ordered = [r for r in runs if r["fresh"].get("requests")]  # work orders: the fresh results count requests
    requests = sum(r["fresh"]["requests"] for r in ordered)
    fulfilled = sum(round(r["fresh"]["fulfilled_rate"] * r["fresh"]["requests"]) for r in ordered)
    return {
        "requests": requests,
        "fulfilled": fulfilled,
        "fulfilled_wilson": wilson_interval(fulfilled, requests) if requests else None,
        "fulfilled_per_seed": [r["fresh"]["fulfilled_rate"] for r in ordered],
        "acts_with": "/".join(sorted({r["acts_with"] for r in runs})),
        "seeds": [r["seed"] for r in runs],
        "finals": finals,
        "iqm": iqm(finals),
        "iqm_ci": stratified_bootstrap([finals]),
        "mean": float(finals.mean()),
        "pooled_wilson": wilson_interval(k, n),
        "episodes": n,
        "mispicks": sum(r["fresh"].get("mispicks", 0) for r in runs),
        "dispensed": sum(r["fresh"].get("dispensed_mispicks", 0) for r in runs),
        "caught": sum(r["fresh"].get("caught_mispicks", 0) for r in runs),
        "reasons": dict(reasons.most_common()),
        "per_drug": {name: ks / ns for name, (ks, ns) in sorted(drugs.items())},
        "curve": {s: (iqm(v), *stratified_bootstrap([v])) for s, v in curve.items()},
        "to_threshold": to_threshold,
        "median_to_threshold": float(np.median(reached)) if len(reached) == len(runs) else None,
        "train_wall_s": [r["train_wall_s"] for r in runs],
        "attempts_per_s": [r["attempts_per_s"] for r in runs],
    }


def summarise_tier(runs: list[dict]) -> dict:
    """Every entry of one tier, best IQM first, with P(first > other) for each other entry."""
    used, left_out = _split_protocols(runs)
    if not used:
        return {"protocol": None, "rows": {}, "order": [], "poi": {}, "left_out": left_out}
    proto = used[0]["protocol"]
    by_entry: dict[str, list[dict]] = defaultdict(list)
    for r in used:
        by_entry[r["entry"]].append(r)
    rows = {e: summarise_entry(rs, proto["threshold"]) for e, rs in by_entry.items()}
    order = sorted(rows, key=lambda e: (-rows[e]["iqm"], -rows[e]["mean"], e))
    best = order[0]
    poi = {  # only between entries with enough seeds for an interval to mean something
        e: (
            probability_of_improvement(rows[best]["finals"], rows[e]["finals"]),
            *poi_interval(rows[best]["finals"], rows[e]["finals"]),
        )
        for e in order[1:]
        if min(len(rows[best]["seeds"]), len(rows[e]["seeds"])) >= MIN_SEEDS
    }
    return {"protocol": proto, "rows": rows, "order": order, "poi": poi, "left_out": left_out}


def aggregate(summaries: dict[str, dict]) -> dict[str, tuple[float, float, float]]:
    """IQM over every tier's seeds (stratified bootstrap interval) for the entries run with >= MIN_SEEDS seeds on every
    tier that has runs (a tier with more seeds weighs more); empty unless at least two entries qualify."""
    summaries = {t: s for t, s in summaries.items() if s["rows"]}
    if len(summaries) < 2:
        return {}
    common = set.intersection(
        *({e for e, r in s["rows"].items() if len(r["seeds"]) >= MIN_SEEDS} for s in summaries.values())
    )
    if len(common) < 2:
        return {}  # one entry's pooled score compares with nothing
    out = {}
    for e in sorted(common):
        groups = [s["rows"][e]["finals"] for s in summaries.values()]
        out[e] = (iqm(np.concatenate(groups)), *stratified_bootstrap(groups))
    return dict(sorted(out.items(), key=lambda kv: -kv[1][0]))


# ----------------------------------------------------------------------------------------------------------- plots
def plot_tier(name: str, summary: dict, out_dir: Path) -> tuple[Path, Path]:
    """``<tier>_curves.png`` (IQM of the periodic evaluations with bootstrap bands) and ``<tier>_final.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    curves, final = out_dir / f"{name}_curves.png", out_dir / f"{name}_final.png"
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for e in summary["order"]:
        c = summary["rows"][e]["curve"]
        steps = sorted(c)
        ax.plot(steps, [c[s][0] for s in steps], marker="o", ms=3, label=e)
        ax.fill_between(steps, [c[s][1] for s in steps], [c[s][2] for s in steps], alpha=0.15)
    ax.axhline(summary["protocol"]["threshold"], color="grey", lw=0.8, ls="--")
    ax.set(xlabel="grasp attempts", ylabel="periodic evaluation success (IQM over seeds)", title=f"tier {name}")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(curves, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.45 * len(summary["order"])))
    for i, e in enumerate(reversed(summary["order"])):
        row = summary["rows"][e]
        lo, hi = row["iqm_ci"]
        ax.errorbar(row["iqm"], i, xerr=[[row["iqm"] - lo], [hi - row["iqm"]]], fmt="o", capsize=4)
        ax.scatter(row["finals"], [i] * len(row["finals"]), s=8, color="grey", zorder=3)
    ax.set_yticks(range(len(summary["order"])), list(reversed(summary["order"])))
    ax.set(xlabel="fresh success: IQM, 95% stratified-bootstrap CI (grey: each seed)", title=f"tier {name}")
    fig.tight_layout()
    fig.savefig(final, dpi=110)
    plt.close(fig)
    return curves, final


# -------------------------------------------------------------------------------------------------------- markdown
def _entry_note(entry: str) -> str:
    path = config_dir() / "algo" / f"{entry}.yaml"
    if not path.is_file():
        return ""
    first = next((ln for ln in path.read_text().splitlines() if ln.startswith("#") and "@package" not in ln), "")
    if not first.lower().startswith("# ablation:"):
        return ""
    return "ablation: " + first.split(":", 1)[1].split("(")[0].split(";")[0].strip()


def _ci(lo_hi: tuple[float, float]) -> str:
    return f"[{lo_hi[0]:.3f}, {lo_hi[1]:.3f}]"


def _verdict(summary: dict) -> str:
    """One computed sentence: is the leader's interval apart from every other entry's?"""
    rows, order = summary["rows"], summary["order"]
    best = order[0]
    if len(order) < 2:
        return f"Only {best} has runs."
    few = [e for e in order if len(rows[e]["seeds"]) < MIN_SEEDS]
    if few:
        return f"Fewer than {MIN_SEEDS} seeds for {', '.join(few)}: no ranking is claimed."
    lo = rows[best]["iqm_ci"][0]
    apart = [e for e in order[1:] if rows[e]["iqm_ci"][1] < lo]
    close = [e for e in order[1:] if e not in apart]
    head = f"**{best}** leads (IQM {rows[best]['iqm']:.3f} {_ci(rows[best]['iqm_ci'])})"
    if not close:
        return f"{head}, its interval apart from every other entry's."
    return f"{head}; its interval overlaps {', '.join(close)}" + (
        f" and is apart from {', '.join(apart)}." if apart else ": no entry is ahead of all others."
    )


def tier_markdown(name: str, summary: dict, png: tuple[Path, Path], root: Path) -> list[str]:
    p, rows, order = summary["protocol"], summary["rows"], summary["order"]
    split = f", fresh split {p['fresh_split']}" if p.get("fresh_split") else ""
    if p.get("fresh_randomization"):
        split += f", sensing {p['fresh_randomization']}"
    lines = [
        f"## Tier `{name}`",
        "",
        tier_description(name) if name in tier_names() else "",
        "",
        f"Protocol: {p['scene']}, catalogue {p['catalogue']}, detector {p['detector']}, randomization "
        f"{p['randomization']}, box context {p['box_channels']}; {p['total_attempts']:,} attempts per run, periodic "
        f"evaluations every {p['eval_every']} attempts on {p['eval_episodes']} fixed scenes (from {p['eval_seed']:,}), "
        f"final checkpoint on {p['fresh_episodes']} fresh scenes from {p['fresh_seed']:,}{split}; threshold "
        f"{p['threshold']}.",
        "",
        _verdict(summary),
        "",
        "| entry | acts with | seeds | fresh success IQM | 95% CI (stratified bootstrap) | mean | per seed "
        "| Wilson of the pooled episodes "
        f"| P({order[0]} > entry) | attempts to {p['threshold']}: median (per seed) | mis-picks dispensed / caught |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in order:
        r = rows[e]
        note = _entry_note(e)
        label = f"{e} ({note})" if note else e
        poi = summary["poi"].get(e)
        poi_s = f"{poi[0]:.2f} {_ci(poi[1:])}" if poi else "-"
        per_seed = ", ".join(f"{v:.4g}" for v in r["finals"])
        reach = ", ".join("never" if s is None else str(s) for s in r["to_threshold"])
        med = "-" if r["median_to_threshold"] is None else f"{r['median_to_threshold']:.0f}"
        lines.append(
            f"| {label} | {r['acts_with']} | {len(r['seeds'])} | {r['iqm']:.4f} | {_ci(r['iqm_ci'])} "
            f"| {r['mean']:.4f} | {per_seed} | "
            f"{_ci(r['pooled_wilson'])} | {poi_s} | {med} ({reach}) | {r['dispensed']} / {r['caught']} |"
        )
    if any(rows[e]["requests"] for e in order):
        lines += [
            "",
            "Requests fulfilled within their motions (work orders: an attempt is one motion of a request; the "
            "Wilson interval treats requests as independent, while a work order's requests share a tote):",
            "",
            "| entry | requests | fulfilled | Wilson of the pooled requests | per seed |",
            "|---|---|---|---|---|",
        ]
        for e in order:
            r = rows[e]
            if r["requests"]:
                per = ", ".join(f"{v:.4g}" for v in r["fulfilled_per_seed"])
                rate = r["fulfilled"] / r["requests"]
                lines.append(f"| {e} | {r['requests']} | {rate:.4f} | {_ci(r['fulfilled_wilson'])} | {per} |")
    for who in FOCUS:
        focus = focus_rows(summary, who)
        if not focus:
            continue
        lines += [
            "",
            f"{who} against each entry (IQM difference and P({who} > entry), stratified-bootstrap 95% "
            "intervals; ahead / behind: the difference's interval excludes 0):",
            "",
        ]
        lines += [f"| entry | IQM({who}) - IQM(entry) | P({who} > entry) | verdict |", "|---|---|---|---|"]
        for f in focus:
            d, p_ = f["difference"], f["poi"]
            lines.append(f"| {f['entry']} | {d[0]:+.4f} {_ci(d[1:])} | {p_[0]:.2f} {_ci(p_[1:])} | {f['verdict']} |")
    rel = [q.relative_to(root).as_posix() for q in png]
    lines += ["", f"![{name} curves]({rel[0]})", "", f"![{name} final]({rel[1]})", ""]
    steps = sorted(set.intersection(*(set(rows[e]["curve"]) for e in order)))
    if steps:
        lines += [
            f"Sample efficiency: the periodic evaluations ({p['eval_episodes']} fixed scenes), IQM over seeds "
            "[95% stratified-bootstrap interval], by attempts trained:",
            "",
        ]
        lines += ["| entry | " + " | ".join(f"{s:,}" for s in steps) + " |", "|---|" + "---|" * len(steps)]
        for e in order:
            c = rows[e]["curve"]
            lines.append(f"| {e} | " + " | ".join(f"{c[s][0]:.2f} {_ci(c[s][1:])}" for s in steps) + " |")
        lines.append("")
    drugs = sorted({d for e in order for d in rows[e]["per_drug"]})
    lines += ["Per drug (fresh success pooled over seeds):", ""]
    lines += ["| entry | " + " | ".join(drugs) + " |", "|---|" + "---|" * len(drugs)]
    for e in order:
        lines.append(f"| {e} | " + " | ".join(f"{rows[e]['per_drug'].get(d, float('nan')):.2f}" for d in drugs) + " |")
    lines += [
        "",
        "Failure reasons (fresh episodes pooled over seeds):",
        "",
        "| entry | episodes | failures |",
        "|---|---|---|",
    ]
    for e in order:
        fails = ", ".join(f"{k} {v}" for k, v in rows[e]["reasons"].items()) or "none"
        lines.append(f"| {e} | {rows[e]['episodes']} | {fails} |")
    lines += ["", "Runs (training wall-clock includes the periodic evaluations; attempts/s of the whole loop):", ""]
    lines += ["| entry | seed | fresh success | training min | attempts/s |", "|---|---|---|---|---|"]
    for e in order:
        r = rows[e]
        for s, f, w, a in zip(r["seeds"], r["finals"], r["train_wall_s"], r["attempts_per_s"], strict=True):
            wall = "-" if w is None else f"{w / 60:.1f}"
            rate = "-" if a is None else f"{a:.1f}"
            lines.append(f"| {e} | {s} | {f:.4f} | {wall} | {rate} |")
    if summary["left_out"]:
        out = [f"{r['dir'].name} ({why})" for r, why in summary["left_out"]]
        lines += ["", "Left out of this tier's tables: " + ", ".join(out) + "."]
    return [*lines, ""]


def write_report(runs_root: Path, out: Path) -> Path:
    """Write ``out/benchmark.md`` and ``out/benchmark/<tier>_{curves,final}.png``; returns the markdown's path."""
    runs = load_runs(runs_root)
    if not runs:
        raise ValueError(f"{runs_root} holds no published benchmark runs (python -m pharmapick.benchmark publish DIR)")
    summaries = {t: summarise_tier(rs) for t, rs in sorted(runs.items())}
    lines = [
        "# Benchmark: tiers and leaderboard",
        "",
        "Generated by `python -m pharmapick.benchmark report` from the committed runs in "
        f"`{runs_root.as_posix()}` (each run's fresh evaluation, periodic evaluations and times; no checkpoints). "
        "Statistics after Agarwal et al. 2021 (rliable): IQM over seeds, 95% stratified-bootstrap intervals "
        f"({RESAMPLES} resamples, percentile), probability of improvement; the IQM is "
        "`pharmapick.stats.iqm`, which weights the seeds at the quartiles by the fraction of them inside "
        "the middle 50% (with 5 seeds: the middle three at 0.3, 0.4, 0.3; rliable's `trim_mean(x, 0.25)` trims "
        "whole seeds and weighs them 1/3 each). The Wilson interval is of the pooled fresh episodes of those "
        'checkpoints: it does not include the spread between seeds, which the bootstrap interval does. "acts with": '
        "the networks an entry is evaluated with (online, or target: the Polyak averages). Runs: "
        "`python -m pharmapick.benchmark run TIER --algos ddpg,td3,sac,self_ddpg --seeds 5`, then "
        "`python -m pharmapick.benchmark publish outputs/benchmark`. A new algorithm enters by adding its module "
        "(`pharmapick/agents/algos/`) and `conf/algo/<name>.yaml`, then running it on the tiers.",
        "",
        "| tier | status | entries x seeds |",
        "|---|---|---|",
    ]
    for t in sorted(set(tier_names()) | set(summaries)):
        if t in summaries and not summaries[t]["rows"]:
            lines.append(f"| {t} | every published run left out (see its section) | - |")
        elif t in summaries:
            s = summaries[t]
            counts = ", ".join(f"{e} x {len(s['rows'][e]['seeds'])}" for e in s["order"])
            lines.append(f"| {t} | {len(s['order'])} entries | {counts} |")
        else:
            lines.append(f"| {t} | no runs committed | `python -m pharmapick.benchmark run {t}` |")
    agg = aggregate(summaries)
    if agg:
        lines += [
            "",
            f"Aggregate over the tiers with runs ({', '.join(summaries)}): IQM of all their fresh "
            "success values, stratified-bootstrap 95% CI.",
            "",
            "| entry | IQM | 95% CI |",
            "|---|---|---|",
        ]
        lines += [f"| {e} | {v[0]:.4f} | {_ci(v[1:])} |" for e, v in agg.items()]
    lines.append("")
    for t, s in summaries.items():
        if not s["rows"]:
            out_ = [f"{r['dir'].name} ({why})" for r, why in s["left_out"]]
            lines += [f"## Tier `{t}`", "", "Every published run is left out: " + ", ".join(out_) + ".", ""]
            continue
        png = plot_tier(t, s, out / "benchmark")
        lines += tier_markdown(t, s, png, out)
    path = out / "benchmark.md"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path
