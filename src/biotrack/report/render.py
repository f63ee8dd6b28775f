"""Writing the report: Markdown, one self-contained HTML file (figures embedded), metrics as CSV and JSON.

Nothing written here carries a time stamp or a timing, so the same seed gives the same bytes.
"""

import base64
import csv
import html
import io
import json
import re

from ..runtime import strict_json
from .document import Figure, Table, Text

THESIS = ("*A novel tracking control of mobile robots based on bioinspired neural dynamics and unscented Kalman filter* "
          "(University of Guelph, 2019)")


# ---- Markdown ---------------------------------------------------------------------------------------


def _md_cell(value):
    return str(value).replace("|", "\\|").replace("\n", " ")


def _md_table(columns, rows):
    lines = ["| " + " | ".join(_md_cell(c) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_md_cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _verdict_rows(report):
    return [(s.verdict.claim, s.verdict.verdict, s.verdict.because) for s in report.sections if s.verdict]


def _figure_order(name):
    """Thesis figures by number (fig-4.2 before fig-4.10), then the report's own."""
    numbers = re.fullmatch(r"fig-(\d+)\.(\d+)", name)
    return (0, int(numbers[1]), int(numbers[2]), "") if numbers else (1, 0, 0, name)


def _figures(report):
    return sorted(((f, s) for s in report.sections for f in s.figures), key=lambda fs: _figure_order(fs[0].name))


def _figure_rows(report):
    return [(f.caption.split(":")[0], s.title, f"figures/{f.name}.png, figures/{f.name}.svg") for f, s in _figures(report)]


def _experiment_rows(report):
    rows = []
    for key, o in report.outcomes.items():
        overrides = ", ".join(f"{k} = {v}" for k, v in o.simulation.overrides.items()) or "–"
        status = f"{o.result.runs} run(s)" if o.ok else f"FAILED: {o.error}"
        rows.append((key, o.simulation.scenario, overrides, status))
    return rows


def _intro(report):
    c = report.config
    return (f"This report reruns every experiment of the thesis {THESIS}, Chapter 4 and Fig. 5.1, with biotrack "
            f"{report.version}, and checks its numbers and claims. Seed {c.seed}; {c.runs} Monte Carlo runs per noise "
            "setting; every noise-free experiment is a single deterministic run. T = 10 s, dt = 0.01 s unless stated. "
            "Noise levels Q and R are variances per pose component. Each verdict is derived from the numbers below it by "
            "the rule stated with it.")


def markdown(report):
    out = ["# biotrack: reproduction of the thesis", "", _intro(report), ""]
    if not report.ok:
        out += ["**Incomplete:** " + "; ".join(report.problems), ""]
    out += ["## Verdicts", "", _md_table(("claim", "verdict", "the numbers"), _verdict_rows(report)), ""]
    out += ["## Figures", "", "Every figure of the thesis's Chapter 4 and Fig. 5.1, redrawn from our simulations with "
            "the thesis's panels: (a) position, (b) angular velocity, (c) linear velocity; where two loops are compared, also "
            "a close-up of (a), (d) each loop's distance to the reference and (e) the estimate's error against the "
            "measurement's; Fig. 4.14 the velocity errors, as the thesis has it.", "",
            _md_table(("figure", "section", "files"), _figure_rows(report)), ""]
    for s in report.sections:
        out += [f"## {s.title}", ""]
        if s.error:
            out += [f"**Not built:** {s.error}", ""]
            continue
        for block in s.blocks:
            if isinstance(block, Text):
                out += [block.text, ""]
            elif isinstance(block, Table):
                out += ([f"**{block.caption}**", ""] if block.caption else []) + [_md_table(block.columns, block.rows), ""]
            elif isinstance(block, Figure):
                files = report.figure_files.get(block.name)
                if files:
                    out += [f"![{block.caption}](figures/{files[0]})", "", f"*{block.caption}* ([SVG](figures/{files[1]}))", ""]
                else:
                    out += [f"*{block.caption}* (figure not drawn)", ""]
        if s.verdict:
            out += [f"**Verdict: {s.verdict.verdict}.** {s.verdict.because}.", "", f"*Rule:* {s.verdict.rule}.", ""]
    out += ["## Experiments run", "", _md_table(("simulation", "scenario", "overrides", "status"), _experiment_rows(report)), "",
            "Metrics of every simulation (mean, std, 95% interval over its runs) are in `metrics.csv`; every number of this "
            "report is in `metrics.json`; the claim 1 sweep is in `sweep.csv`.", ""]
    return "\n".join(out)


# ---- HTML ---------------------------------------------------------------------------------------------

_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; max-width: 1200px; margin: 2em auto;
       padding: 0 1.2em; color: #222; line-height: 1.5; }
h1 { border-bottom: 2px solid #444; padding-bottom: .3em; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2.2em; }
.scroll { overflow-x: auto; margin: 1em 0; }
table { border-collapse: collapse; font-size: .88em; }
th, td { border: 1px solid #ccc; padding: .3em .6em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .3em; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #444; }
.verdict { background: #f6f8fa; border-left: 4px solid #888; padding: .6em 1em; }
.confirmed { border-left-color: #2e7d32; }
.correction { border-left-color: #ef6c00; }
.not { border-left-color: #c62828; }
.rule { font-size: .88em; color: #555; }
.problem { background: #ffebee; padding: .6em 1em; }
"""


def _inline(text):
    """Plain text to HTML: escaped, with `code` and **bold** spans."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _html_table(columns, rows, caption=""):
    head = "".join(f"<th>{_inline(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_inline(str(v))}</td>" for v in row) + "</tr>" for row in rows)
    cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
    return f'<div class="scroll"><table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


def _verdict_class(verdict):
    return {"confirmed": "confirmed", "confirmed with a correction": "correction"}.get(verdict, "not")


def to_html(report, figure_dir):
    """The whole report as one HTML document; figures are embedded as base64 PNG, nothing is referenced."""
    parts = [f"<h1>biotrack: reproduction of the thesis</h1><p>{_inline(_intro(report).replace('*', ''))}</p>"]
    if not report.ok:
        parts.append(f'<p class="problem"><strong>Incomplete:</strong> {_inline("; ".join(report.problems))}</p>')
    parts.append("<h2>Verdicts</h2>" + _html_table(("claim", "verdict", "the numbers"), _verdict_rows(report)))
    links = "".join(f'<tr><td><a href="#{html.escape(f.name)}">{_inline(f.caption.split(":")[0])}</a></td>'
                    f'<td>{_inline(s.title)}</td><td>figures/{html.escape(f.name)}.png, .svg</td></tr>' for f, s in _figures(report))
    parts.append("<h2>Figures</h2><p>Every figure of the thesis's Chapter 4 and Fig. 5.1, redrawn from our simulations with "
                 "the thesis's panels: (a) position, (b) angular velocity, (c) linear velocity; where two loops are compared, also "
                 "a close-up of (a), (d) each loop's distance to the reference and (e) the estimate's error against the "
                 "measurement's; Fig. 4.14 the velocity errors, as the thesis has it. The PNG and SVG files are "
                 "in the report's <code>figures</code> folder.</p>"
                 '<div class="scroll"><table><thead><tr><th>figure</th><th>section</th><th>files</th></tr></thead>'
                 f"<tbody>{links}</tbody></table></div>")
    for s in report.sections:
        parts.append(f'<h2 id="{html.escape(s.key)}">{_inline(s.title)}</h2>')
        if s.error:
            parts.append(f'<p class="problem"><strong>Not built:</strong> {_inline(s.error)}</p>')
            continue
        for block in s.blocks:
            if isinstance(block, Text):
                parts.append(f"<p>{_inline(block.text)}</p>")
            elif isinstance(block, Table):
                parts.append(_html_table(block.columns, block.rows, block.caption))
            elif isinstance(block, Figure):
                files = report.figure_files.get(block.name)
                if files:
                    data = base64.b64encode((figure_dir / files[0]).read_bytes()).decode("ascii")
                    parts.append(f'<figure id="{html.escape(block.name)}"><img alt="{html.escape(block.caption)}" src="data:image/png;base64,{data}">'
                                 f"<figcaption>{_inline(block.caption)}</figcaption></figure>")
                else:
                    parts.append(f"<p><em>{_inline(block.caption)}</em> (figure not drawn)</p>")
        if s.verdict:
            v = s.verdict
            parts.append(f'<div class="verdict {_verdict_class(v.verdict)}"><strong>Verdict: {_inline(v.verdict)}.</strong> '
                         f'{_inline(v.because)}.<div class="rule">Rule: {_inline(v.rule)}.</div></div>')
    parts.append("<h2>Experiments run</h2>" + _html_table(("simulation", "scenario", "overrides", "status"), _experiment_rows(report)))
    parts.append("<p>Metrics of every simulation are in <code>metrics.csv</code>, every number of this report in "
                 "<code>metrics.json</code>, the claim 1 sweep in <code>sweep.csv</code>.</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>biotrack: reproduction of the thesis</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


# ---- metrics files ---------------------------------------------------------------------------------------


def metrics_rows(report):
    """One row per simulation and metric: mean, std and the 95% interval of the mean over its runs."""
    from ..analysis.metrics import UNITS

    rows = []
    for key, o in report.outcomes.items():
        if not o.ok:
            continue
        overrides = json.dumps(o.simulation.overrides, sort_keys=True)
        for name, s in o.metrics.summary().items():
            rows.append({"simulation": key, "scenario": o.simulation.scenario, "overrides": overrides,
                         "runs": o.result.runs, "seed": o.result.seed, "metric": name, "unit": UNITS[name],
                         "mean": repr(s["mean"]), "std": _maybe(s["std"]),
                         "ci95_low": _maybe(s["ci95"] and s["ci95"][0]), "ci95_high": _maybe(s["ci95"] and s["ci95"][1])})
    return rows


def _maybe(x):
    """A number for the CSV, empty where there is none (the std and interval of a single run)."""
    return "" if x is None else repr(float(x))


def _csv(rows, columns):
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def metrics_csv(report):
    rows = metrics_rows(report)
    columns = ("simulation", "scenario", "overrides", "runs", "seed", "metric", "unit", "mean", "std", "ci95_low", "ci95_high")
    return _csv(rows, columns)


def sweep_csv(report):
    section = next((s for s in report.sections if s.key == "claim-1" and not s.error), None)
    if section is None:
        return None
    sweep = section.data["sweep"]
    return _csv([{k: repr(v) for k, v in row.items()} for row in sweep], tuple(sweep[0]))


def metrics_json(report):
    doc = {
        "biotrack": report.version,
        "seed": report.config.seed,
        "runs": report.config.runs,
        "complete": report.ok,
        "verdicts": [{"section": s.key, "claim": s.verdict.claim, "verdict": s.verdict.verdict,
                      "because": s.verdict.because, "rule": s.verdict.rule} for s in report.sections if s.verdict],
        "sections": {s.key: ({"error": s.error} if s.error else s.data) for s in report.sections},
        "simulations": {
            key: ({"scenario": o.simulation.scenario, "overrides": o.simulation.overrides, "runs": o.result.runs,
                   "seed": o.result.seed, "metrics": o.metrics.summary()} if o.ok else
                  {"scenario": o.simulation.scenario, "overrides": o.simulation.overrides, "error": o.error})
            for key, o in report.outcomes.items()
        },
    }
    return strict_json.dumps(doc, indent=1) + "\n"
