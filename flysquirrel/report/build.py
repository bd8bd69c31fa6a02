"""The reproduction report, from run_dir/results.json alone and the figure files it lists (no simulation).

`render_markdown` and `render_html` are pure: results dict -> text. Both render the same list of blocks
(`_blocks`): headings, paragraphs, tables, figures and a folded code block, so the two stay twins. The HTML
is one self-contained file (figures as base64 data URIs, inline CSS); the Markdown links the figures by
their path relative to the run folder. Section order: Table III (closed loop, open loop), policy metrics,
training, stage timings, experiments, figures by section, discussion, then versions / seed / config.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path, PurePosixPath
from urllib.parse import quote

from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path

SCHEMA = "flysquirrel.results/1"
REQUIRED = ("preset", "seed", "created_utc", "versions", "config", "stage_timings_s", "table3", "policy_metrics",
            "training", "experiments", "figures", "discussion")
CONTROLLERS = {"residual": "residual RL", "nominal": "nominal (folded)", "naive": "naive RL", "base": "base policy",
               "pilot": "pilots", "open": "always open"}
"""Table III column order and names; unknown controllers follow under their own key."""
SECTIONS = {"fig6": "Fig. 6 — reference vs actual (nominal)", "fig7": "Fig. 7 — wing action",
            "fig8": "Fig. 8 — deceleration", "training": "Learning curves", "experiments": "Beyond the paper",
            "animation": "Animation"}
METRICS = {"v_B": "v_B [m/s]", "v_E": "v_E [m/s]", "decreased_velocity": "v_B − v_E [m/s]",
           "mean_action_accel": "mean a_t before B", "opening_time_rel_b_s": "opening − t_B [s]",
           "saturation_fraction": "saturated steps", "pitch_rmse_deg": "pitch RMSE [deg]"}
TRAINING = {"wall_s": "wall time [s]", "iterations": "iterations", "iteration_s": "s / iteration"}
DIGITS = {"wall_s": 1}
"""Decimals of a column of plain numbers where not 3."""
MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
DASH = "—"
RERUN = "rerun `flysquirrel reproduce --out DIR` (add --force to replace it)"

# ----------------------------------------------------------------------------- reading and checking


def check_results(results: object, source: str = "results.json") -> dict:
    """Raise DataError unless `results` is a results dict of this version's schema with every key."""
    found = results.get("schema") if isinstance(results, dict) else None
    if found != SCHEMA:
        raise DataError(f"{source}: results schema {found!r}, this version reads {SCHEMA!r}; {RERUN}")
    missing = [k for k in REQUIRED if k not in results]
    if missing:
        raise DataError(f"{source}: results lack {', '.join(missing)}; {RERUN}")
    return results


def load_results(run_dir: Path) -> dict:
    """run_dir/results.json, checked (DataError if missing, not JSON or of another schema)."""
    path = Path(run_dir) / "results.json"
    if not path.is_file():
        raise DataError(f"{path}: no results file; run `flysquirrel reproduce --out {Path(run_dir)}` first")
    try:
        results = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a JSON results file ({exc}); {RERUN}") from exc
    return check_results(results, str(path))


def _figure_path(fig: dict, source: str) -> PurePosixPath:
    rel = PurePosixPath(str(fig.get("path", "")))
    if not str(fig.get("path", "")) or rel.is_absolute() or ".." in rel.parts:
        raise DataError(f"{source}: figure path {fig.get('path')!r} must be relative to the run folder; {RERUN}")
    return rel


# ----------------------------------------------------------------------------- numbers


def _num(x: object, digits: int = 4) -> str:
    """A table cell: floats with `digits` decimals, None / NaN as a dash, anything else as text."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    if not isinstance(x, float):  # int, bool, str
        return str(x)
    if x != 0 and abs(x) < 10.0 ** -digits:
        return f"{x:.2e}"
    return f"{x:.{digits}f}"


def _stat(cell: object, where: str, digits: int = 4) -> str:
    """{"mean": m, "std": s, ...} -> "m ± s"; a missing cell -> a dash."""
    if cell is None:
        return DASH
    if not isinstance(cell, dict) or "mean" not in cell:
        raise DataError(f"results.json: {where} must be {{'mean': ..., 'std': ...}}, got {cell!r}; {RERUN}")
    mean, std = cell["mean"], cell.get("std")
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return DASH
    return _num(mean, digits) if std is None else f"{_num(mean, digits)} ± {_num(std, digits)}"


def _diff(sim: object, paper: float | None) -> tuple[str, str]:
    """sim - paper in m/s and in % of the paper, or dashes."""
    mean = sim.get("mean") if isinstance(sim, dict) else None
    if mean is None or paper is None or (isinstance(mean, float) and math.isnan(mean)):
        return DASH, DASH
    d = float(mean) - float(paper)
    return f"{d:+.4f}", f"{100.0 * d / float(paper):+.2f} %"


def _ordered(keys, known: dict) -> list[str]:
    """The known keys in their order, then the others in the order given."""
    keys = list(dict.fromkeys(keys))
    return [k for k in known if k in keys] + [k for k in keys if k not in known]


def _by_duration(per_duration: dict, where: str) -> list[tuple[str, object]]:
    try:
        return sorted(per_duration.items(), key=lambda kv: float(kv[0]))
    except (TypeError, ValueError) as exc:
        raise DataError(f"results.json: {where} keys must be durations like '2.0', got {list(per_duration)}; "
                        f"{RERUN}") from exc


# ----------------------------------------------------------------------------- blocks


def _table3(table3: dict, loop: str) -> list[tuple]:
    """One row per duration: each controller present (mean ± std), the paper's two, sim - paper.

    The open-loop nominal is the closed-loop one where the open loop lacks it (wings always folded:
    no feedback, the same flight); such cells are marked with a dagger.
    """
    cells, borrowed = {}, False
    for t, cell in _by_duration(table3, "table3"):
        cells[t] = dict(cell.get(loop) or {})
        closed_nominal = (cell.get("closed_loop") or {}).get("nominal")
        if loop == "open_loop" and "nominal" not in cells[t] and closed_nominal is not None:
            cells[t]["nominal"], borrowed = closed_nominal, True
    present = _ordered([k for c in cells.values() for k in c], CONTROLLERS)
    names = [CONTROLLERS.get(k, k) + (" †" if k == "nominal" and borrowed else "") for k in present]
    columns = ["T [s]", *names, "paper residual", "paper nominal", "Δ residual [m/s]", "Δ residual",
               "Δ nominal [m/s]", "Δ nominal"]
    rows, counts = [], set()
    for t, row in cells.items():
        counts |= {c["n"] for c in row.values() if isinstance(c, dict) and "n" in c}
        p_res, p_nom = table3[t].get("paper_residual"), table3[t].get("paper_nominal")
        rows.append([t, *(_stat(row.get(k), f"table3.{t}.{loop}.{k}") for k in present), _num(p_res), _num(p_nom),
                     *_diff(row.get("residual"), p_res), *_diff(row.get("nominal"), p_nom)])
    n = DASH if not counts else str(min(counts)) if len(counts) == 1 else f"{min(counts)}–{max(counts)}"
    note = f"mean ± std over n = {n} episodes per cell; Δ = simulated − paper (absolute, and in % of the paper)."
    if borrowed:
        note += " † wings always folded: no feedback, so the open-loop flight is the closed-loop one."
    title = ("closed loop (the policy flies the simulator)" if loop == "closed_loop"
             else "open loop (the wing sequence replayed, as in the paper's real flights)")
    return [("h", 3, f"Table III, {title}"), ("table", columns, rows), ("p", note)]


def _keyed_table(rows: list[tuple[list[str], dict]], first: list[str], known: dict, where: str, stat: bool) -> tuple:
    """A table of (leading cells, {column key: value}) rows; with stat the values are {"mean", "std"} cells."""
    keys = _ordered([k for _, values in rows for k in values], known)
    out = []
    for lead, values in rows:
        cells = [DASH if k not in values else _stat(values[k], f"{where}.{'.'.join(lead)}.{k}", 3) if stat
                 else _num(values[k], DIGITS.get(k, 3)) for k in keys]
        out.append([*lead, *cells])
    return ("table", [*first, *(known.get(k, k) for k in keys)], out)


def _experiments(experiments: dict) -> list[tuple]:
    out: list[tuple] = []
    for name, exp in experiments.items():
        cols, rows = exp.get("columns"), exp.get("rows")
        if not isinstance(cols, list) or not isinstance(rows, list) or any(len(row) != len(cols) for row in rows):
            raise DataError(f"results.json: experiment {name!r} needs 'columns' and 'rows' of as many cells; {RERUN}")
        out.append(("h", 3, str(exp.get("title", name))))
        if exp.get("description"):
            out.append(("p", str(exp["description"])))
        out.append(("table", [str(c) for c in cols], [[_num(x) for x in row] for row in rows]))
    return out or [("p", "None in this run.")]


def _figures(figures: list) -> list[tuple]:
    groups: dict[str, list[tuple]] = {s: [] for s in SECTIONS}
    for fig in figures:
        section = fig.get("section") if isinstance(fig, dict) else fig
        if section not in SECTIONS:
            raise DataError(f"results.json: figure section {section!r} is not one of {', '.join(SECTIONS)}; {RERUN}")
        groups[section].append(("figure", _figure_path(fig, "results.json"), str(fig.get("caption", ""))))
    out: list[tuple] = []
    for section, figs in groups.items():
        if figs:
            out += [("h", 3, SECTIONS[section]), *figs]
    return out or [("p", "None in this run.")]


def _blocks(results: dict) -> list[tuple]:
    """The report as blocks: ("h", level, text), ("p", text), ("table", columns, rows), ("figure", path,
    caption), ("code", summary, text); every cell already a string."""
    r = check_results(results)
    none = ("p", "Not run in this preset.")
    out: list[tuple] = [
        ("h", 1, "flysquirrel reproduction report"),
        ("p", "Kang, Lee, Han, “A highly maneuverable flying squirrel drone with controllable foldable wings” "
              f"(IROS 2023), reproduced in simulation. Preset {r['preset']}, seed {r['seed']}, created "
              f"{r['created_utc']}. Built from results.json alone (schema {SCHEMA})."),
        ("h", 2, "Table III — decrease in forward speed during deceleration, v_B − v_E [m/s]"),
    ]
    out += _table3(r["table3"], "closed_loop") + _table3(r["table3"], "open_loop") if r["table3"] else [none]
    out.append(("h", 2, "Policy metrics (mean ± std)"))
    pm = [([t, CONTROLLERS.get(c, c)], per[c]) for t, per in _by_duration(r["policy_metrics"], "policy_metrics")
          for c in _ordered(per, CONTROLLERS)]
    out.append(_keyed_table(pm, ["T [s]", "controller"], METRICS, "policy_metrics", True) if pm else none)
    out.append(("h", 2, "Training"))
    training = [([name], values) for name, values in r["training"].items()]
    out.append(_keyed_table(training, ["run"], TRAINING, "training", False) if training else none)
    out.append(("h", 2, "Stage timings"))
    timings = r["stage_timings_s"]
    out.append(("table", ["stage", "time [s]"], [[k, _num(v, 1)] for k, v in timings.items()]
                + [["total", _num(float(sum(timings.values())), 1)]]))
    out += [("h", 2, "Beyond the paper"), *_experiments(r["experiments"])]
    out += [("h", 2, "Figures"), *_figures(r["figures"])]
    out += [("h", 2, "Discussion"), *([("p", str(par)) for par in r["discussion"]] or [("p", "None in this run.")])]
    run = [["preset", str(r["preset"])], ["seed", str(r["seed"])], ["created (UTC)", str(r["created_utc"])],
           ["schema", SCHEMA], *([f"version: {k}", str(v)] for k, v in r["versions"].items())]
    out += [("h", 2, "Run"), ("table", ["item", "value"], run),
            ("code", "config", json.dumps(r["config"], indent=2, sort_keys=False))]
    return out


# ----------------------------------------------------------------------------- renderers


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render_markdown(results: dict) -> str:
    """The report as Markdown; figures are linked by their path relative to the run folder."""
    lines: list[str] = []
    for block in _blocks(results):
        kind = block[0]
        if kind == "h":
            lines += ["#" * block[1] + " " + block[2], ""]
        elif kind == "p":
            lines += [block[1], ""]
        elif kind == "table":
            _, columns, rows = block
            lines.append("| " + " | ".join(_md_cell(c) for c in columns) + " |")
            lines.append("|" + "---|" * len(columns))
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            lines.append("")
        elif kind == "figure":
            _, path, caption = block
            lines += [f"![{_md_cell(caption).replace(']', ')')}]({quote(str(path))})", "", f"*{caption}*", ""]
        elif kind == "code":
            lines += [f"<details><summary>{block[1]}</summary>", "", "```json", block[2], "```", "", "</details>", ""]
    return "\n".join(lines)


CSS = (
    "body{font-family:system-ui,sans-serif;max-width:62rem;margin:2rem auto;padding:0 1rem;color:#222;"
    "line-height:1.45}table{border-collapse:collapse;margin:.6rem 0;font-size:.85rem}"
    "th,td{border:1px solid #ccc;padding:.2rem .5rem;text-align:right}th{background:#f2f2f2}"
    "td:first-child,th:first-child{text-align:left}figure{margin:1rem 0}img{max-width:100%}"
    "figcaption{font-size:.85rem;color:#555}pre{background:#f6f6f6;padding:.6rem;overflow:auto;font-size:.8rem}"
)


def _data_uri(run_dir: Path, rel: PurePosixPath) -> str:
    path = Path(run_dir) / rel
    mime = MIME.get(path.suffix.lower())
    if mime is None:
        raise DataError(f"{path}: figures must be {', '.join(MIME)} files to embed; {RERUN}")
    if not path.is_file():
        raise DataError(f"{path}: figure listed in results.json is missing; {RERUN}")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def render_html(results: dict, run_dir: Path) -> str:
    """The report as one self-contained HTML page: the figures under run_dir embedded as data URIs."""
    esc = html.escape
    body: list[str] = []
    for block in _blocks(results):
        kind = block[0]
        if kind == "h":
            body.append(f"<h{block[1]}>{esc(block[2])}</h{block[1]}>")
        elif kind == "p":
            body.append(f"<p>{esc(block[1])}</p>")
        elif kind == "table":
            _, columns, rows = block
            head = "".join(f"<th>{esc(c)}</th>" for c in columns)
            cells = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>" for row in rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{cells}</tbody></table>")
        elif kind == "figure":
            _, path, caption = block
            body.append(f'<figure><img src="{_data_uri(run_dir, path)}" alt="{esc(caption)}">'
                        f"<figcaption>{esc(caption)} <code>{esc(str(path))}</code></figcaption></figure>")
        elif kind == "code":
            body.append(f"<details><summary>{esc(block[1])}</summary><pre>{esc(block[2])}</pre></details>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<title>flysquirrel reproduction report</title>"
            f"<style>{CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def build_report(run_dir: Path) -> tuple[Path, Path]:
    """Write run_dir/report.html and run_dir/report.md (atomically) from run_dir/results.json and the
    figures it lists; returns (html path, markdown path)."""
    run_dir = Path(run_dir)
    results = load_results(run_dir)
    page = render_html(results, run_dir)  # raises before anything is written if a figure is missing
    text = render_markdown(results)
    html_path, md_path = run_dir / "report.html", run_dir / "report.md"
    with atomic_path(html_path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    with atomic_path(md_path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return html_path, md_path
