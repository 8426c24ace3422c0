"""``report.html``: the benchmark in one self-contained page (inline CSS, figures as inline PNGs).

``render_report(leaderboard, figures, meta)`` gives the page's text: the suite, what
produced it (versions, config hashes, the machine's load), the suite's ranking
(``<table id="leaderboard">``, with a note on the experiments whose robot declares interface
limits, which the tier "interface limit crossed" re-ranks), the rule, then per experiment its
leaderboard (the interface check's torque-rate and jerk ratios and rejected samples among its
columns) with the best value of each column in bold, the failures in words, the small-multiples figure,
the e_max scatter and a relative link to its Rerun recording.  No script, no request
outside the file: it opens from a disk or a mail attachment as it is.
"""

from __future__ import annotations

import base64
import html
import math
from typing import Any, Sequence

from atls.bench import rules
from atls.bench.leaderboard import ExperimentInfo, Leaderboard, best_pool, best_values, contends

__all__ = ["render_report", "CSS"]

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:0;color:#1d2330;
background:#fff;font-size:14px;line-height:1.45}
main{max-width:1400px;margin:0 auto;padding:16px 18px 40px}
h1{font-size:24px;margin:4px 0 2px}h2{font-size:19px;margin:28px 0 6px;border-bottom:2px solid #e3e7ee;padding-bottom:3px}
h3{font-size:15px;margin:16px 0 4px}
.meta{color:#4a5263;font-size:13px}.note{color:#4a5263;font-size:12.5px;max-width:1100px}
table{border-collapse:collapse;margin:6px 0 10px;font-size:12px}
th,td{border:1px solid #d9dee7;padding:2px 4px;text-align:right;white-space:nowrap}
span.m1{color:#6a3d9a}span.m2{color:#9a5b00}span.m3,span.m4{color:#b3261e}
.scroll{overflow-x:auto;max-width:100%}
th{background:#f1f4f9;font-weight:600;vertical-align:bottom}
td.l,th.l{text-align:left}
tr.clean td.v{color:#17663a;font-weight:600}tr.interface td.v{color:#6a3d9a;font-weight:600}
tr.crossed td.v{color:#9a5b00;font-weight:600}
tr.lost td.v,tr.failed td.v{color:#b3261e;font-weight:600}
b.best{color:#0b4fb3}
table#leaderboard{font-size:14px}table#leaderboard td.rank{font-weight:700}
ul.fail{margin:4px 0 10px 18px;padding:0;font-size:13px}ul.fail li{margin:2px 0}
.figs{display:flex;flex-wrap:wrap;gap:14px;align-items:flex-start}
.figs img{border:1px solid #e3e7ee}img.sm{max-width:100%}img.sc{max-width:100%}
code{background:#f1f4f9;padding:0 3px;border-radius:3px}
.warn{color:#b3261e;font-weight:600}
"""


def _e(v: Any) -> str:
    return html.escape(str(v))


def _fmt(v: Any, spec: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float) and v == 0.0:
        v = 0.0
    return format(v, spec)


def _cell(e: dict, key: str, best: dict[str, float], spec: str = ".3g", in_pool: bool = True) -> str:
    v = e.get(key)
    text = _fmt(v, spec)
    if v is not None and in_pool and contends(e, key) and v == best.get(key):
        return f'<b class="best">{text}</b>'
    return text


def _img(png: bytes, cls: str, alt: str) -> str:
    return f'<img class="{cls}" alt="{_e(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


_ROW_CLASS = {rules.CLEAN: "clean", rules.INTERFACE: "interface", rules.CROSSED: "crossed", rules.LOST: "lost",
              rules.FAILED: "failed"}

_MARKS = {rules.CLEAN: "", rules.INTERFACE: "◆", rules.CROSSED: "▲", rules.LOST: "✕", rules.FAILED: "!"}
"""The ranking table's mark of each tier."""


def _declares_interface(e: dict) -> bool:
    """Whether the entry's robot declares an interface limit (some ratio to one exists)."""
    return any(e.get(k) is not None for k in ("tau_rate_max_ratio", "jerk_max_ratio", "accel_max_ratio"))


def _board(info: ExperimentInfo, entries: Sequence[dict]) -> str:
    u = info.units
    best = best_values(entries)
    pool = {id(e) for e in best_pool(entries)}
    head = ("rank", "scaler", "verdict", f"e_max<br>[{u['q']}]", f"e_max, seeds<br>median / worst [{u['q']}]",
            f"e_max meas., seeds<br>median / worst [{u['q']}]", "t / t<sub>TOPP-RA</sub>",
            "t<sub>complete</sub><br>[s]", "delay<br>[s]", "τ sat<br>[s]", "q̇ sat<br>[s]", f"τ excess<br>[{u['tau']}] (rel.)",
            f"q̇<sub>d</sub> excess<br>[{u['qdot']}]", "ẋ over ẋ⁺<br>(rel.)", "τ̇ /<br>limit", "jerk /<br>limit",
            "rejected<br>samples", "µs /<br>cycle", "failed<br>runs")
    out = ['<div class="scroll"><table class="board" id="board-' + _e(info.name) + '"><tr>'
           + "".join(f'<th class="{"l" if i in (1, 2) else ""}">{h}</th>' for i, h in enumerate(head)) + "</tr>"]
    for e in entries:
        c = lambda k, spec=".3g": _cell(e, k, best, spec, id(e) in pool)  # noqa: E731
        cells = [str(e["rank"]), _e(e["scaler"]), _e(e["verdict"]), c("e_max"),
                 f"{c('e_max_median')} / {c('e_max_worst')}",
                 f"{c('e_max_measured_median')} / {c('e_max_measured_worst')}", c("t_over_toppra", ".3f"),
                 c("t_complete", ".3f"), c("delay", ".3f"), c("torque_saturation_s"), c("velocity_saturation_s"),
                 f"{c('torque_excess')} ({c('torque_excess_rel')})", c("velocity_ref_excess"),
                 c("velocity_bound_left_worst_rel"), c("tau_rate_max_ratio"), c("jerk_max_ratio"),
                 c("interface_rejected", ".0f") if _declares_interface(e) else _fmt(None),
                 c("compute_us_median", ".1f"), c("failed_runs", "d")]
        klass = {1: ' class="l"', 2: ' class="l v"'}
        out.append(f'<tr class="{_ROW_CLASS[e["tier"]]}">'
                   + "".join(f"<td{klass.get(i, '')}>{x}</td>" for i, x in enumerate(cells)) + "</tr>")
    return "\n".join(out) + "</table></div>"


def _failures(entries: Sequence[dict]) -> str:
    items = [f"<li><b>{_e(e['scaler'])}</b>: {_e('; '.join(e['failures']))}.</li>" for e in entries if e["failures"]]
    return f'<ul class="fail">{"".join(items)}</ul>' if items else '<p class="note">No failures.</p>'


def _experiment(info: ExperimentInfo, entries: Sequence[dict], figs: tuple[bytes, bytes] | None) -> str:
    noise = f"noisy runs: {_e(info.noise)}" if info.noise else "no noisy run (each scaler runs once, noise-free)"
    parts = [f'<h2 id="x-{_e(info.name)}">{_e(info.name)}</h2>',
             f'<p class="meta">{_e(info.description)}<br>{noise}; path size in joint space '
             f"{info.path_size:.4g} {_e(info.units['q'])}, path lost above e_max = {info.threshold:.3g} "
             f"{_e(info.units['q'])}; r ends at {info.r_t_end:.3f} s of {info.duration:g} s; config "
             f"<code>{_e(info.config_hash)}</code></p>", _board(info, entries), "<h3>Failures</h3>",
             _failures(entries)]
    if info.reproduced is False:
        parts.append(f'<p class="warn">The figures\' re-runs did not reproduce the table: {_e("; ".join(info.mismatches))}</p>')
    if figs is not None:
        parts.append('<div class="figs">' + _img(figs[0], "sm", f"{info.name}: small multiples")
                     + _img(figs[1], "sc", f"{info.name}: e_max against completion time") + "</div>")
    if info.rrd:
        parts.append(f'<p class="meta">Every scaler\'s noise-free run in Rerun: <a href="{_e(info.rrd)}">{_e(info.rrd)}</a> '
                     f"(<code>rerun {_e(info.rrd)}</code>)</p>")
    return "\n".join(parts)


def _ranking(lb: Leaderboard) -> str:
    names = [x.name for x in lb.experiments]
    head = ["rank", "scaler", "mean rank", "clean"] + [f'<a href="#x-{_e(n)}">{_e(n)}</a>' for n in names]
    rows = ["<tr>" + "".join(f'<th class="{"l" if i == 1 else ""}">{h}</th>' for i, h in enumerate(head)) + "</tr>"]
    verdict = {(e["experiment"], e["scaler"]): e for e in lb.entries}
    for r in lb.ranking:
        cells = [f'<td class="rank">{r["rank"]}</td>', f'<td class="l">{_e(r["scaler"])}</td>',
                 f'<td>{r["mean_rank"]:.2f}</td>', f'<td>{r["clean"]} of {r["experiments"]}</td>']
        for n in names:
            e = verdict.get((n, r["scaler"]))
            tip = f' title="{_e(e["verdict"])}"' if e else ""
            mark = f' <span class="m{e["tier"]}">{_MARKS[e["tier"]]}</span>' if e and e["tier"] else ""
            cells.append(f"<td{tip}>{r['ranks'][n]}{mark}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return '<table id="leaderboard">' + "\n".join(rows) + "</table>" + _interface_note(lb)


def _interface_note(lb: Leaderboard) -> str:
    """Beside the ranking: which experiments' robots declare interface limits, and that the tier
    "interface limit crossed" re-ranks them (on purpose: what a real controller would reject counts)."""
    declared = [x for x in lb.experiments if x.interface_source]
    if not declared:
        return ""
    where = "; ".join(f"{_e(x.name)} ({_e(x.interface_source)})" for x in declared)
    crossed = sorted({e["scaler"] for e in lb.entries if e["tier"] == rules.INTERFACE})
    who = (f" Here {', '.join(_e(s) for s in crossed)} land{'s' if len(crossed) == 1 else ''} in it."
           if crossed else "")
    return (f'<p class="note"><b>Interface limits</b> are declared in: {where}. The tier “interface limit '
            "crossed” (◆, between clean and bound crossed) re-ranks these experiments on purpose: a scaler whose "
            "samples a real arm's controller would reject is no longer clean there, whatever it was before the "
            f"check came.{who}</p>")


def _provenance(lb: Leaderboard, meta: dict[str, Any]) -> str:
    versions = meta.get("versions", {})
    v = ", ".join(f"{_e(k)} {_e(x) if x else '(missing)'}" for k, x in versions.items())
    rows = "".join(f'<tr><td class="l">{_e(x.name)}</td><td class="l"><code>{_e(x.config_hash)}</code></td>'
                   f'<td class="l">{_e(x.config)}</td><td class="l">'
                   f'{"yes" if x.reproduced else ("no" if x.reproduced is False else "not re-run")}</td></tr>'
                   for x in lb.experiments)
    return (f'<h2>Provenance</h2><p class="meta">Versions: {v}; filter core {_e(meta.get("filter_core", "?"))}; '
            f'suite file {_e(meta.get("suite_file", ""))}.</p>'
            '<table><tr><th class="l">experiment</th><th class="l">config hash</th><th class="l">config</th>'
            f'<th class="l">re-runs reproduce the table</th></tr>{rows}</table>')


def _separation(lb: Leaderboard) -> str:
    """What this bench's runs say about the path-lost threshold: the largest e_max over the path's size
    among the runs that held the path, the smallest among those that lost it (completed runs)."""
    size = {x.name: x.path_size for x in lb.experiments}
    held = [(e["e_max"] / size[e["experiment"]], e) for e in lb.entries
            if e["tier"] < rules.LOST and e["e_max"] is not None]
    lost = [(e["e_max"] / size[e["experiment"]], e) for e in lb.entries
            if e["tier"] == rules.LOST and e["completed"] and e["e_max"] is not None]
    parts = []
    if held:
        r, e = max(held, key=lambda t: t[0])
        parts.append(f"the runs that held the path stay at or below {100 * r:.2g} % of its size ({e['scaler']} on "
                     f"{e['experiment']})")
    if lost:
        r, e = min(lost, key=lambda t: t[0])
        parts.append(f"those that lost it are at {100 * r:.2g} % and more ({e['scaler']} on {e['experiment']})")
    return (" In this bench " + ", ".join(parts) + ".") if parts else ""


def _rule(lb: Leaderboard) -> str:
    return (f'<h2>How to read it</h2><p class="note"><b>Ranking.</b> {_e(rules.RULE)}</p>'
            f'<p class="note"><b>Path lost.</b> {_e(rules.PATH_LOST_RULE[0].upper() + rules.PATH_LOST_RULE[1:])}.'
            f"{_e(_separation(lb))}</p>"
            f'<p class="note"><b>Interface limits.</b> '
            f"{_e(rules.INTERFACE_RULE[0].upper() + rules.INTERFACE_RULE[1:])}.</p>"
            '<p class="note"><b>Columns.</b> e_max is the largest ‖q<sub>d</sub> − q‖ in the robot\'s joint unit '
            "(against the true q, or the measured q with its noise); the columns without “seeds” are the "
            "noise-free run's; τ excess is the largest excess of the unsaturated torque command (8) over its bound "
            "(6); q̇<sub>d</sub> excess that of the reference joint velocity Γ′(x) ẋ over (7); “ẋ over ẋ⁺” the "
            "largest excess of the path velocity over its bound (15), relative; τ̇ / limit and jerk / limit the "
            "largest rate of the applied torque and of the reference acceleration over the robot's interface limit, "
            "and rejected samples those a real controller would reject (“–” where the robot declares no interface "
            "limit); µs / cycle the median time of one scaler <code>sample()</code> call. Smaller is better in every "
            "column; the best value of each column among the scalers that held the path in an experiment is in <b class=\"best\">bold blue</b> "
            "(TOPP-RA's ratio to itself left out); “–”: no such figure (no noisy run, the path not completed). "
            "In the ranking table ◆ marks an interface limit crossed, ▲ a bound crossed, ✕ the path lost, ! a "
            "failed run. TOPP-RA plans offline over the whole path: it is the reference of the completion-time "
            "ratio.</p>")


def render_report(lb: Leaderboard, figures: dict[str, tuple[bytes, bytes]], meta: dict[str, Any]) -> str:
    """The page (see the module text); ``figures`` maps an experiment to its (small multiples,
    scatter) PNGs, ``meta`` holds the header's facts (versions, wall time, load, backend, runs)."""
    load = meta.get("load")
    load_text = f"; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the start" if load else ""
    header = (f'<h1>atls bench: {_e(lb.suite)}</h1><p class="meta">{_e(lb.description)}</p>'
              f'<p class="meta">{_e(meta.get("created", ""))}; {len(lb.experiments)} experiments × '
              f'{len(lb.scalers)} scalers, {meta.get("runs", "?")} runs ({lb.failed_runs} failed; '
              f'{meta.get("new_runs", "?")} run by this invocation in {meta.get("grid_wall_s", 0):.0f} s on '
              f'{_e(meta.get("backend", "?"))}{load_text}); noise seeds {_e(meta.get("seeds", ""))}; '
              f'atls {_e(meta.get("versions", {}).get("atls", "?"))}.</p>')
    body = [header, "<h2>Ranking over the suite</h2>", _ranking(lb), _rule(lb)]
    for info in lb.experiments:
        body.append(_experiment(info, lb.experiment(info.name), figures.get(info.name)))
    body.append(_provenance(lb, meta))
    return ('<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1"><title>atls bench: {_e(lb.suite)}'
            f"</title><style>{CSS}</style></head><body><main>\n" + "\n".join(body) + "\n</main></body></html>\n")
