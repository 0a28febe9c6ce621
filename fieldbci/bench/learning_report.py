"""Tables (markdown) and figures (PNG) of the learning bench's evaluation sections, from the
result dict of `fieldbci.bench.learning_eval.run_sections`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fieldbci.bench.paired import METRIC_BY_KEY, METRICS, fmt_ci, order_line

TABLE_HEAD = ["policy", "link", "completed / runs", *(m.label for m in METRICS), "runs losing a follower"]


def _row(name: str, point: str, summ: dict[str, Any]) -> list[str]:
    ms = summ["metrics"]
    return [name, point, f"{summ['completed']} / {summ['runs']}", *(fmt_ci(ms[m.key]) for m in METRICS),
            str(summ["runs_losing_a_follower"])]


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *("| " + " | ".join(r) + " |" for r in rows)]


def _summary_block(section: dict[str, Any]) -> list[str]:
    rows: list[list[str]] = []
    bad: list[str] = []
    for pt in (p["name"] for p in section["points"]):
        for name, summ in section["table"][pt].items():
            rows.append(_row(name, pt, summ))
            bad += [f"- {name}, {pt}: {b['mission']} seed {b['seed']}: {b['status']}: {b['error'] or '-'}"
                    for b in summ["not_completed"]]
    lines = _md_table(TABLE_HEAD, rows)
    if bad:
        lines += ["", f"Runs that did not complete ({len(bad)}; left out of every mean, counted in the first column):",
                  *bad]
    return lines


def _order_block(section: dict[str, Any]) -> list[str]:
    if not section.get("order"):
        return []
    lines = ["", "Paper order (claimed: " + " > ".join(_order_names(section)) + "), paired over the same mission "
             "and seed, 95 % CI:", ""]
    for pt, results in section["order"].items():
        lines += [f"- {order_line(r, pt)}" for r in results]
    return lines


def _order_names(section: dict[str, Any]) -> list[str]:
    names: list[str] = []
    for results in section["order"].values():
        for r in results:
            for n in (r["better"], r["worse"]):
                if n not in names:
                    names.append(n)
    return names


def _intro(settings: dict[str, Any], n: int, seed: int, per_mission: int) -> str:
    return (f"{n} missions of {Path(settings['family']).name} (family seed {seed}), {per_mission} run(s) per mission "
            f"and point ({n * per_mission} runs per point; run k has seed {settings['run_seed']} + k for every "
            "policy), headless JSBSim; means with 95 % CI (Student t) over the completed runs."
            + (f" Flights stopped at {settings['max_sim_s']:g} s of sim time." if settings.get("max_sim_s") else ""))


def markdown(result: dict[str, Any]) -> str:
    st = result["settings"]
    lines: list[str] = []
    if "robustness" in result:
        lines += ["## Robustness: link quality", "", _intro(st, st["n"], st["family_seed"], st["runs_per_mission"]),
                  "Extra loss points set `radio.extra_loss` and switch the missions' own bursts off; burst points "
                  f"set extra loss 0 and Gilbert-Elliott bursts with {100 * st['burst_bad_fraction']:g} % of the "
                  f"time in the bad state (drop probability {st['burst_bad_loss']:g} there).", ""]
        builtin = [k for k, v in st["policies"].items() if v in ("expert", "expert-telemetry", "hover")]
        if builtin:
            lines += [f"Note: {', '.join(builtin)} (builtin followers) take the master's state from the simulator "
                      "(truth, or every vehicle's noisy GPS), never from its broadcast: the link conditions do not "
                      "reach them; their rows are the same missions and seeds flown again.", ""]
        lines += _summary_block(result["robustness"]) + _order_block(result["robustness"]) + [""]
    if "generalisation" in result:
        g = result["generalisation"]
        lines += ["## Generalisation: unseen missions at their own radio", "",
                  _intro(st, g["n_missions"], g["family_seed"], st["gen_runs_per_mission"]), ""]
        lines += _summary_block(g) + _order_block(g) + [""]
    if "ablation" in result:
        a = result["ablation"]
        lines += [f"## Ablation: paired against {a['reference']}", "",
                  _intro(st, st["n"], st["family_seed"], st["runs_per_mission"]), ""]
        lines += _summary_block(a) + [""]
        head = ["policy", "link", f"slot error - {a['reference']} (m)", f"reward - {a['reference']}", "pairs",
                "pairs left out (policy / reference incomplete)", "slot error verdict"]
        rows = []
        for pt, per in a["differences"].items():
            for name, d in per.items():
                se, rw = d["slot_error_m"]["difference"], d["normalized_reward"]["difference"]
                rows.append([name, pt, fmt_ci(se), fmt_ci(rw), str(se["n_pairs"]),
                             f"{se['a_not_completed']} / {se['b_not_completed']}", d["slot_error_m"]["text"]])
        lines += _md_table(head, rows) + _order_block(a) + [""]
    return "\n".join(lines)


def _colours(names: list[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {n: cmap(i % 10) for i, n in enumerate(names)}


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write and close a figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _plot_robustness(section: dict[str, Any], stem: str, out: Path) -> Path:
    import matplotlib.pyplot as plt

    pts = section["points"]
    loss = [p for p in pts if p["kind"] == "loss"]
    burst = [p for p in pts if p["kind"] == "burst"]
    names = list(next(iter(section["table"].values())))
    colours = _colours(names)
    keys = ("slot_error_m", "normalized_reward", "followers_lost")
    cols = [c for c in (loss, burst) if c]
    fig, axes = plt.subplots(len(keys), len(cols), figsize=(5.2 * len(cols), 2.9 * len(keys)), squeeze=False)
    for j, group in enumerate(cols):
        xs = [float(p["x"]) for p in group]
        for i, key in enumerate(keys):
            ax = axes[i][j]
            plotted: list[float] = []
            for k, name in enumerate(names):
                stats = [section["table"][p["name"]][name]["metrics"][key] for p in group]
                sel = [(x, s) for x, s in zip(xs, stats, strict=True) if s["mean"] is not None]
                if not sel:
                    continue
                x = [a for a, _ in sel]
                m = [float(s["mean"]) for _, s in sel]
                c = [float(s["ci95"] or 0.0) for _, s in sel]
                plotted += m
                if group is loss:
                    ax.plot(x, m, "-o", color=colours[name], label=name, ms=4)
                    ax.fill_between(x, [a - b for a, b in zip(m, c, strict=True)],
                                    [a + b for a, b in zip(m, c, strict=True)], color=colours[name], alpha=0.18, lw=0)
                else:  # few points: offset each policy a little so the bars do not hide each other
                    dx = (k - (len(names) - 1) / 2) * 0.1
                    ax.errorbar([a + dx for a in x], m, yerr=c, fmt="o", color=colours[name], capsize=3, label=name,
                                ms=4)
            if key == "slot_error_m" and plotted and min(plotted) > 0.0:  # errors span decades
                ax.set_yscale("log")
            ax.set_ylabel(METRIC_BY_KEY[key].label, fontsize=8)
            ax.grid(alpha=0.3)
            if i == len(keys) - 1:
                ax.set_xlabel("radio.extra_loss" if group is loss else "mean burst length (s)")
            if group is burst:
                ax.set_xticks(xs)
                ax.set_xlim(min(xs) - 0.4 - 0.05 * len(names), max(xs) + 0.4 + 0.05 * len(names))
        axes[0][j].set_title("extra loss" if group is loss else "Gilbert-Elliott bursts", fontsize=10)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("learning bench, robustness: mean and 95 % CI over the completed runs", fontsize=10)
    return _save(fig, out / f"{stem}-robustness.png")


def _plot_generalisation(section: dict[str, Any], stem: str, out: Path) -> Path:
    import matplotlib.pyplot as plt

    table = section["table"]["own radio"]
    names = list(table)
    colours = _colours(names)
    fig, axes = plt.subplots(1, 2, figsize=(max(6.4, 1.3 * len(names) * 2), 3.4))
    for ax, key in zip(axes, ("slot_error_m", "normalized_reward"), strict=True):
        plotted: list[float] = []
        for x, name in enumerate(names):
            s = table[name]["metrics"][key]
            if s["mean"] is not None:
                plotted.append(float(s["mean"]))
                ax.errorbar([x], [s["mean"]], yerr=[s["ci95"] or 0.0], fmt="o", color=colours[name], capsize=4)
        ax.set_xticks(range(len(names)), names, fontsize=8, rotation=20)
        ax.set_ylabel(METRIC_BY_KEY[key].label, fontsize=8)
        if key == "slot_error_m" and plotted and min(plotted) > 0.0:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    fig.suptitle(f"learning bench, generalisation: {section['n_missions']} unseen missions (family seed "
                 f"{section['family_seed']}), own radio; mean and 95 % CI", fontsize=9)
    return _save(fig, out / f"{stem}-generalisation.png")


def _plot_ablation(section: dict[str, Any], stem: str, out: Path) -> Path:
    import matplotlib.pyplot as plt

    diffs = section["differences"]
    labels, means, cis = [], [], []
    for pt, per in diffs.items():
        for name, d in per.items():
            s = d["slot_error_m"]["difference"]
            labels.append(f"{name}\n{pt}")
            means.append(s["mean"])
            cis.append(s["ci95"] or 0.0)
    fig, ax = plt.subplots(figsize=(6.4, 0.5 * max(len(labels), 2) + 1.5))
    ys = list(range(len(labels)))
    for y, m, c in zip(ys, means, cis, strict=True):
        if m is not None:
            ax.errorbar([m], [y], xerr=[c], fmt="o", color="tab:blue", capsize=4)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(ys, labels, fontsize=7)
    ax.set_xlabel(f"paired slot error difference, policy - {section['reference']} (m); < 0: policy better")
    ax.grid(alpha=0.3)
    fig.suptitle("learning bench, ablation: mean paired difference and 95 % CI", fontsize=10)
    return _save(fig, out / f"{stem}-ablation.png")


def figures(result: dict[str, Any], out: Path) -> list[Path]:
    """The PNGs of the sections in `result`, named after the family: learning-FAMILY-SECTION.png."""
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    stem = f"learning-{Path(result['settings']['family']).stem}"
    written = []
    if "robustness" in result:
        written.append(_plot_robustness(result["robustness"], stem, out))
    if "generalisation" in result:
        written.append(_plot_generalisation(result["generalisation"], stem, out))
    if "ablation" in result:
        written.append(_plot_ablation(result["ablation"], stem, out))
    return written
