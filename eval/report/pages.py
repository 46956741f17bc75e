"""The summary as pages: the terminal table (rich), report.md and a self-contained report.html.

Each is a rendering of the one summary dict (`trajcheck.eval.report.summary.summarize`) and
its tables, so the terminal, `--json` and the files never disagree. Figures are
(file name, caption, PNG bytes) triples (`flagged_figures`).

Text that comes from files (scenario names, run ids and keys, channel names, reasons, paths,
captions) is escaped for each page: rich markup for the terminal, Markdown and HTML for
report.md (`markdown_text`, `markdown_code`), HTML for report.html, so it always reads as the
text it is and never as markup, a link, a table cell or a script.
"""

from __future__ import annotations

import base64
import html
import re
import urllib.parse
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from trajcheck.core.jsonio import to_json
from trajcheck.eval.detect.labels import ANOMALOUS, NORMAL, UNKNOWN
from trajcheck.eval.report.about import about_lines
from trajcheck.eval.report.detector_figures import figure_name
from trajcheck.eval.report.summary import METRIC_HEADERS, RUN_HEADERS, metric_table, run_table

if TYPE_CHECKING:
    from rich.console import Console

__all__ = [
    "NOTES",
    "figure_anchor",
    "figure_page",
    "html_page",
    "markdown_code",
    "markdown_page",
    "markdown_table",
    "markdown_text",
    "print_summary",
]


def print_summary(summary: Mapping[str, Any], console: Console | None = None) -> None:
    """The terminal table (rich): runs per scenario, then the metrics where truth exists."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = console or Console()
    table = Table(
        title=f"trajcheck report: {summary['n_anomalous']} of {summary['n_runs']} runs anomalous"
    )
    rows = run_table(summary)
    # The terminal is narrow: the run id goes under the run's name and a column left empty is
    # left out.
    keep = [i for i in range(len(RUN_HEADERS) - 1) if i < 3 or any(r[i] for r in rows)]
    for i in keep:
        table.add_column(RUN_HEADERS[i], overflow="fold", no_wrap=i == 2)
    style = {ANOMALOUS: "bold red", NORMAL: "green", UNKNOWN: "yellow"}
    previous = None
    for row in rows:
        if previous is not None and row[0] != previous:
            table.add_section()
        previous = row[0]
        cells = [escape(c) for c in row]  # a name like "[/]" is text, not rich markup
        cells[2] = f"[{style[row[2]]}]{cells[2]}[/]"
        if row[1] != row[-1]:
            cells[1] += f"\n[dim]{cells[-1]}[/]"
        table.add_row(*(cells[i] for i in keep))
    console.print(table)
    rows = metric_table(summary)
    if rows:
        mt = Table(title="Metrics against ground truth (training runs excluded)")
        for h in METRIC_HEADERS:
            mt.add_column(h, overflow="fold")
        for row in rows:
            mt.add_row(*row)
        console.print(mt)
    else:
        console.print("No ground truth for these runs: metrics not computed.")


def _intro(
    summary: Mapping[str, Any], code: Callable[[str], str], text: Callable[[str], str]
) -> list[str]:
    """The opening lines: how many runs are anomalous, what was read, the count per scenario.

    code(path) and text(name) format what comes from files for the page (Markdown or HTML).
    First the tool, the date and the model (`about.about_lines`), where the summary has them.
    """
    lines = [
        *about_lines(summary, code, text),
        f"{summary['n_anomalous']} of {summary['n_runs']} runs anomalous.",
        f"Scores: {code(str(summary['scores']))}"
        + (f"; lake: {code(str(summary['lake']))}" if summary["lake"] else "")
        + (f"; model: {code(str(summary['model']))}" if summary["model"] else "")
        + ".",
    ]
    scen = ", ".join(
        f"{text(str(s['scenario']))}: {s[ANOMALOUS]}/{s['runs']} anomalous"
        + (f" ({s[UNKNOWN]} unknown)" if s[UNKNOWN] else "")
        for s in summary["scenarios"]
    )
    lines.append(f"Per scenario: {scen}.")
    return lines


NOTES = (
    "Metrics use the runs with ground truth, training runs excluded. Shares of runs or events "
    "(detection, false alarms, event recall, attribution) are given as k of n with an exact "
    "(Clopper-Pearson) interval; the other intervals are percentile bootstraps over runs (runs "
    "resampled with replacement), not shown with fewer than 5 runs. A run statistic is shown as "
    "a multiple of its threshold: over 1x is anomalous. Per-sample precision, recall and "
    "F1 are unadjusted: every sample counts once against the ground-truth anomalous intervals; "
    "no point adjustment. Samples labelled unknown are left out of them. Time to detection is "
    "the first flagged sample at or after the fault onset, on detected faulty runs. Attribution "
    "counts detected runs whose faulty joint is known (a link fault counts as its parent joint). "
    "A sample is anomalous when any of its joint tests is, so its nominal exceedance is up to "
    "the number of joints times the per-test rate."
)


#: Control characters (newlines included) would end a table row or a paragraph: a space each.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
#: Markdown's inline punctuation: emphasis, code, links and images, table cells, strike-through,
#: math, headings; and `_` except between two letters or digits (`l_leg_kny` cannot emphasise).
_MARKDOWN_PUNCTUATION = re.compile(r"[\\`*\[\]|~$#]|(?<![^\W_])_|_(?![^\W_])")


def markdown_text(text: str) -> str:
    """`text` as literal Markdown: it renders as itself, on one line, and cannot start a link,
    emphasis, code, a table cell or raw HTML (`&`, `<`, `>` as HTML entities, as report.html
    has them; the rest backslash-escaped)."""
    flat = _CONTROL.sub(" ", str(text))
    return html.escape(_MARKDOWN_PUNCTUATION.sub(lambda m: "\\" + m[0], flat), quote=False)


def markdown_code(text: str) -> str:
    """`text` as a Markdown code span: fenced by one backtick more than its longest run of
    backticks, so nothing inside ends it (code spans show their content verbatim)."""
    flat = _CONTROL.sub(" ", str(text))
    fence = "`" * (max((len(m) for m in re.findall(r"`+", flat)), default=0) + 1)
    pad = " " if flat.startswith("`") or flat.endswith("`") else ""
    return f"{fence}{pad}{flat}{pad}{fence}"


def markdown_table(
    headers: Sequence[str],
    rows: Sequence[Sequence[str]],
    links: Mapping[int, str] | None = None,
    link_col: int = 1,
) -> list[str]:
    """A Markdown (GitHub) table as lines: header, rule, one line per row; every cell is
    literal text (`markdown_text`: a `|` or a newline in a cell stays in the cell). links: row
    index -> URL; that row's cell in column `link_col` links to it."""
    links = links or {}

    def cell(k: int, i: int, c: str) -> str:
        text = markdown_text(c)
        if i == link_col and k in links:
            return f"[{text}]({urllib.parse.quote(links[k], safe='/#')})"
        return text

    return [
        "| " + " | ".join(markdown_text(h) for h in headers) + " |",
        "|" + "---|" * len(headers),
        *(
            "| " + " | ".join(cell(k, i, c) for i, c in enumerate(row)) + " |"
            for k, row in enumerate(rows)
        ),
    ]


def _figure_rows(
    summary: Mapping[str, Any], figures: Sequence[tuple[str, str, bytes]]
) -> dict[int, str]:
    """Row index of the runs table -> the file name of that run's figure, where it has one."""
    names = {name for name, _, _ in figures}
    return {
        k: figure_name(r["run_id"])
        for k, r in enumerate(summary["runs"])
        if figure_name(r["run_id"]) in names
    }


def figure_anchor(name: str) -> str:
    """The HTML id of the figure of file name `name` (`figure_name`)."""
    return "fig-" + name.removesuffix(".png")


def markdown_page(summary: Mapping[str, Any], figures: Sequence[tuple[str, str, bytes]]) -> str:
    """report.md: intro, runs table, metrics table and notes, figures linked as figures/NAME."""
    intro = _intro(summary, markdown_code, markdown_text)
    lines = ["# trajcheck report", "", *intro, "", "## Runs", ""]
    linked = _figure_rows(summary, figures)
    links = {k: f"figures/{name}" for k, name in linked.items()}
    lines += markdown_table(RUN_HEADERS, run_table(summary), links)
    rows = metric_table(summary)
    lines += ["", "## Metrics", ""]
    if rows:
        lines += [*markdown_table(METRIC_HEADERS, rows), "", NOTES]
    else:
        lines.append("No ground truth for these runs: metrics not computed.")
    if figures:
        lines += ["", "## Figures", ""]
        for name, caption, _ in figures:
            text = markdown_text(caption)
            lines += [f"![{text}](figures/{urllib.parse.quote(name)})", "", text, ""]
    return "\n".join(lines) + "\n"


_CSS = (
    "body{font-family:system-ui,sans-serif;margin:2em;max-width:72em}"
    "table{border-collapse:collapse;margin:1em 0;font-size:.9em}"
    "td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}"
    "th{background:#f3f3f3}.anomalous{color:#b00;font-weight:bold}.normal{color:#070}"
    ".unknown{color:#a60}img{max-width:100%}figure{margin:1.5em 0}"
)


def _html_table(
    headers: Sequence[str],
    rows: Sequence[Sequence[str]],
    verdict_col: int = -1,
    links: Mapping[int, str] | None = None,
    link_col: int = 1,
) -> str:
    """An HTML table; the cells of column `verdict_col` get their verdict as CSS class; links:
    row index -> in-page anchor that row's cell in column `link_col` links to."""
    links = links or {}
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = []
    for k, row in enumerate(rows):
        cells = []
        for i, c in enumerate(row):
            cls = f' class="{html.escape(c)}"' if i == verdict_col else ""
            text = html.escape(str(c))
            if i == link_col and k in links:
                text = f'<a href="#{html.escape(links[k])}">{text}</a>'
            cells.append(f"<td{cls}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _html_code(text: str) -> str:
    return f"<code>{html.escape(text)}</code>"


def _html_figure(name: str, caption: str, png: bytes) -> str:
    """One figure, embedded as base64 PNG, with its anchor (`figure_anchor`) and caption."""
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure id="{html.escape(figure_anchor(name))}"><img alt="{html.escape(caption)}" '
        f'src="data:image/png;base64,{data}"><figcaption>{html.escape(caption)}</figcaption>'
        "</figure>"
    )


def figure_page(title: str, caption: str, png: bytes) -> str:
    """A self-contained HTML page of one figure (`trajcheck plot --out FILE.html`)."""
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>{_html_figure('run.png', caption, png)}</body></html>\n"
    )


def html_page(summary: Mapping[str, Any], figures: Sequence[tuple[str, str, bytes]]) -> str:
    """report.html: the Markdown page's content, figures embedded as base64 PNG and the summary
    as JSON in a `<script id="summary">`; no external reference, readable offline."""
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        f"<title>trajcheck report</title><style>{_CSS}</style></head><body>",
        "<h1>trajcheck report</h1>",
        *(f"<p>{line}</p>" for line in _intro(summary, _html_code, html.escape)),
        "<h2>Runs</h2>",
        _html_table(
            RUN_HEADERS,
            run_table(summary),
            verdict_col=2,
            links={k: figure_anchor(n) for k, n in _figure_rows(summary, figures).items()},
        ),
        "<h2>Metrics</h2>",
    ]
    rows = metric_table(summary)
    if rows:
        parts += [_html_table(METRIC_HEADERS, rows), f"<p>{html.escape(NOTES)}</p>"]
    else:
        parts.append("<p>No ground truth for these runs: metrics not computed.</p>")
    if figures:
        parts.append("<h2>Figures</h2>")
        parts += [_html_figure(name, caption, png) for name, caption, png in figures]
    parts.append(
        '<script type="application/json" id="summary">'
        + html.escape(to_json(summary))
        + "</script></body></html>"
    )
    return "\n".join(parts) + "\n"
