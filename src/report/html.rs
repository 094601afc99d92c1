//! `report.html`: the report as one self-contained page to open from the file system. It is
//! `report.md` rendered (pulldown-cmark), every chart inlined as the SVG `page` drew beside
//! its PNG, with what only a browser can add: the controllers' heatmaps side by side on one
//! colour scale per statistic, each cell carrying its numbers in an SVG `<title>` (shown on
//! hover, no script needed), every cell of the study in one sortable table, and headings
//! with anchors and a table of contents. Styles and the few lines of script (sorting a
//! table by a header) are inline: the page requests nothing.

use std::fmt::Write as _;
use std::path::Path;

use pulldown_cmark::{CowStr, Event, HeadingLevel, Options, Parser, Tag, TagEnd};

use super::format::{cell_title, coord, esc, fail_text, g, quantile_text};
use super::side;
use crate::analysis::aggregate::{CellSummary, find};
use crate::results::read::Results;
use crate::study::Study;

/// The most cells the page's table of every cell lists (beyond: `cells.csv`).
pub const TABLE_CELLS: usize = 5000;

const STYLE: &str = r#"
:root { color-scheme: light; }
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: #1a1a1a; background: #fff; margin: 0; }
main { max-width: 1100px; margin: 0 auto; padding: 1rem 1.25rem 4rem; }
h1 { font-size: 1.7rem; margin: 0.5rem 0 1rem; }
h2 { font-size: 1.35rem; margin-top: 2.2rem; border-bottom: 1px solid #ddd; padding-bottom: 0.2rem; }
h3 { font-size: 1.1rem; margin-top: 1.6rem; }
a { color: #0b57a4; }
code { font: 13px/1.4 ui-monospace, "DejaVu Sans Mono", monospace; background: #f3f3f3; padding: 0 0.2em; border-radius: 3px; overflow-wrap: anywhere; }
.table-wrap { overflow-x: auto; margin: 0.8rem 0; }
th code, td code { overflow-wrap: normal; white-space: nowrap; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #d0d0d0; padding: 0.25rem 0.5rem; text-align: left; vertical-align: top; }
th { background: #f0f0f0; position: sticky; top: 0; }
th[aria-sort] { cursor: pointer; }
th[aria-sort]::after { content: " \2195"; color: #777; }
th[aria-sort="ascending"]::after { content: " \2191"; color: #000; }
th[aria-sort="descending"]::after { content: " \2193"; color: #000; }
tbody tr:nth-child(even) { background: #fafafa; }
figure { margin: 1rem 0; overflow-x: auto; }
figure svg { display: block; max-width: none; height: auto; }
figcaption { font-size: 13px; color: #444; margin-top: 0.3rem; }
nav.toc { background: #f7f7f7; border: 1px solid #e2e2e2; padding: 0.5rem 1rem; font-size: 14px; }
nav.toc ol { margin: 0.2rem 0; padding-left: 1.4rem; }
.side { display: flex; flex-wrap: wrap; gap: 1rem; align-items: flex-start; }
.note { font-size: 13px; color: #444; }
@media print {
  body { font-size: 11pt; }
  main { max-width: none; padding: 0; }
  nav.toc { display: none; }
  figure, table, .side { break-inside: avoid; }
  th { position: static; }
  th[aria-sort]::after { content: none; }
  a { color: inherit; }
}
"#;

/// Sorts a table by the column of a clicked header: numbers (the leading number of a
/// cell such as `0.0230 [0.0211, 0.0263]`; `∞` above all; `–` below) or text.
const SCRIPT: &str = r#"
(function () {
  function key(t) {
    t = t.trim();
    if (t.indexOf("\u221e") === 0) return Infinity;
    var m = t.match(/^-?\d+(\.\d+)?(e[-+]?\d+)?/i);
    return m ? parseFloat(m[0]) : null;
  }
  document.querySelectorAll("table.sortable").forEach(function (table) {
    var heads = table.querySelectorAll("thead th");
    var named = Array.prototype.some.call(heads, function (h) { return h.textContent.trim() !== ""; });
    if (!named || !table.tBodies.length || table.tBodies[0].rows.length < 2) return;
    heads.forEach(function (th, col) {
      th.setAttribute("aria-sort", "none");
      th.tabIndex = 0;
      function sort() {
        var asc = th.getAttribute("aria-sort") !== "ascending";
        heads.forEach(function (h) { h.setAttribute("aria-sort", "none"); });
        th.setAttribute("aria-sort", asc ? "ascending" : "descending");
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = a.cells[col].textContent, y = b.cells[col].textContent;
          var p = key(x), q = key(y), r;
          if (p !== null && q !== null) r = p < q ? -1 : p > q ? 1 : 0;
          else if (p !== null) r = -1;
          else if (q !== null) r = 1;
          else r = x.localeCompare(y);
          return asc ? r : -r;
        });
        rows.forEach(function (row) { body.appendChild(row); });
      }
      th.addEventListener("click", sort);
      th.addEventListener("keydown", function (e) { if (e.key === "Enter" || e.key === " ") { e.preventDefault(); sort(); } });
    });
  });
})();
"#;

/// A heading's anchor: its words, lower case, joined by `-`.
fn slug(text: &str) -> String {
    let mut s = String::new();
    for ch in text.chars().flat_map(char::to_lowercase) {
        if ch.is_alphanumeric() {
            s.push(ch);
        } else if !s.ends_with('-') && !s.is_empty() {
            s.push('-');
        }
    }
    s.trim_end_matches('-').to_string()
}

/// Every cell and controller in one sortable table.
fn every_cell(s: &Study, cells: &[CellSummary]) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<div class=\"table-wrap\"><table class=\"sortable\" id=\"every-cell-table\"><thead><tr><th scope=\"col\">cell</th>"
    );
    for a in &s.sweep {
        let _ = write!(out, "<th scope=\"col\"><code>{}</code></th>", esc(&a.key));
    }
    out.push_str("<th scope=\"col\">controller</th><th scope=\"col\">runs</th><th scope=\"col\">diverged [95 % CI]</th><th scope=\"col\">ub p50 [rad]</th><th scope=\"col\">ub p95 [rad]</th><th scope=\"col\">ub max [rad]</th></tr></thead><tbody>");
    for c in cells.iter().take(TABLE_CELLS) {
        let _ = write!(out, "<tr><td>{}</td>", c.cell);
        for (_, v) in &c.coords {
            let _ = write!(out, "<td>{}</td>", coord(*v));
        }
        let _ = write!(
            out,
            "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&c.controller),
            c.n,
            fail_text(c),
            quantile_text(c.metric("ub"), "p50"),
            quantile_text(c.metric("ub"), "p95"),
            g(c.metric("ub").max)
        );
    }
    out.push_str("</tbody></table></div>");
    if cells.len() > TABLE_CELLS {
        let _ = write!(
            out,
            "<p class=\"note\">The first {TABLE_CELLS} of {} rows; all in <a href=\"cells.csv\">cells.csv</a>.</p>",
            cells.len()
        );
    }
    out
}

/// The controller whose heatmap over the two swept axes the chart `stem` is
/// (`heat_<controller>_<statistic>`; the longest name that fits, as `adrc` is a prefix of
/// `adrc_predictor`).
fn heatmap_of<'a>(res: &'a Results, stem: &str) -> Option<&'a str> {
    if res.study.sweep.len() != 2 {
        return None;
    }
    let rest = stem.strip_prefix("heat_")?;
    res.study
        .controllers
        .iter()
        .map(|c| c.name())
        .filter(|n| rest.starts_with(&format!("{n}_")))
        .max_by_key(|n| n.len())
}

/// A heatmap's SVG (as `heatmap::heatmap` draws it: a background, then one `<rect/>` per
/// cell, row by row from the first value of the second axis) with each cell's numbers in
/// a `<title>`; `None` where the drawing does not have that layout.
fn with_titles(res: &Results, svg: &str, controller: &str) -> Option<String> {
    let s = &res.study;
    let (nx, ny) = (s.sweep[0].values.len(), s.sweep[1].values.len());
    let mut out = String::with_capacity(svg.len() + nx * ny * 200);
    let mut rest = svg;
    // The background, then the cells.
    for k in 0..=nx * ny {
        let at = rest.find("<rect ")?;
        let end = at + rest[at..].find("/>")?;
        out.push_str(&rest[..end]);
        rest = &rest[end + 2..];
        if k == 0 {
            out.push_str("/>");
            continue;
        }
        let cell = (k - 1) as u64;
        let c = find(&res.agg.cells, cell, controller)?;
        let _ = write!(out, "><title>{}</title></rect>", esc(&cell_title(c)));
    }
    out.push_str(rest);
    Some(out)
}

/// The smallest text the page shows [px].
pub const MIN_TEXT_PX: f64 = 11.5;

/// A chart's SVG drawn at a size where its smallest text is at least [`MIN_TEXT_PX`]
/// (its `width` and `height` scaled; the `viewBox` keeps the drawing).
fn legible(svg: &str) -> String {
    let sizes = svg
        .split("font-size=\"")
        .skip(1)
        .filter_map(|t| t.split('"').next()?.parse::<f64>().ok());
    let min = sizes.fold(f64::INFINITY, f64::min);
    let head_end = svg.find('>').unwrap_or(0);
    let head = &svg[..head_end];
    let attr = |name: &str| -> Option<f64> {
        let at = head.find(&format!(" {name}=\""))? + name.len() + 3;
        head[at..].split('"').next()?.parse().ok()
    };
    let (Some(w), Some(h)) = (attr("width"), attr("height")) else {
        return svg.to_string();
    };
    if !(min.is_finite() && min < MIN_TEXT_PX) {
        return svg.to_string();
    }
    let k = MIN_TEXT_PX / min;
    let new_head = head
        .replacen(
            &format!(" width=\"{w}\""),
            &format!(" width=\"{:.0}\"", w * k),
            1,
        )
        .replacen(
            &format!(" height=\"{h}\""),
            &format!(" height=\"{:.0}\"", h * k),
            1,
        );
    format!("{new_head}{}", &svg[head_end..])
}

/// The stem of the tool's own chart that an image's destination names: `charts/<stem>.png`
/// with a stem of letters, digits, `_`, `-` and `.` (no folder, no `..`); `None` for any
/// other image.
fn chart_stem(dest: &str) -> Option<&str> {
    let stem = dest.strip_prefix("charts/")?.strip_suffix(".png")?;
    let ok = !stem.is_empty()
        && !stem.starts_with('.')
        && stem
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
    ok.then_some(stem)
}

/// The SVG of chart `stem` in `dir/charts/`: a regular file (not a link) inside that
/// folder, or why not.
fn chart_svg(dir: &Path, stem: &str) -> Result<String, String> {
    let rel = format!("charts/{stem}.svg");
    let path = dir.join(&rel);
    match std::fs::symlink_metadata(&path) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Err(format!("{rel} is not a regular file")),
        Err(e) => return Err(format!("{rel} cannot be read: {e}")),
    }
    std::fs::read_to_string(&path).map_err(|e| format!("{rel} cannot be read: {e}"))
}

/// Whether a link's destination stays inside the results folder: relative, no scheme, no
/// parent folder, not absolute (`#anchor` included).
fn local_link(dest: &str) -> bool {
    !dest.contains(':') && !dest.starts_with('/') && !dest.split('/').any(|p| p == "..")
}

/// The events of `md` with each paragraph that is only a chart's PNG replaced by the chart
/// inlined from its SVG in `dir`, and each heading given an anchor. What the markdown holds
/// beyond the tool's own constructs is shown as text: raw HTML as its characters, any other
/// image as its alternative text, a link that leaves the folder as its text.
fn events<'a>(res: Option<&Results>, md: &'a str, dir: &Path) -> Result<Vec<Event<'a>>, String> {
    let evs: Vec<Event> = Parser::new_ext(md, Options::ENABLE_TABLES)
        .map(|e| match e {
            Event::Html(t) | Event::InlineHtml(t) => Event::Text(t),
            e => e,
        })
        .collect();
    let mut out = Vec::with_capacity(evs.len());
    let mut k = 0;
    while k < evs.len() {
        // [Start(Paragraph), Start(Image), Text…, End(Image), End(Paragraph)]
        if let (Event::Start(Tag::Paragraph), Some(Event::Start(Tag::Image { dest_url, .. }))) =
            (&evs[k], evs.get(k + 1))
        {
            let mut j = k + 2;
            let mut alt = String::new();
            while let Some(Event::Text(t)) = evs.get(j) {
                alt.push_str(t);
                j += 1;
            }
            if let (
                Some(Event::End(TagEnd::Image)),
                Some(Event::End(TagEnd::Paragraph)),
                Some(stem),
            ) = (evs.get(j), evs.get(j + 1), chart_stem(dest_url.as_ref()))
            {
                let text = match chart_svg(dir, stem) {
                    Ok(t) => t,
                    Err(why) => {
                        out.push(Event::Html(CowStr::from(format!(
                            "<p class=\"note\">(The chart {} is missing: {}. Run <code>mc-study report</code> on this folder to draw it again.)</p>\n",
                            esc(&alt),
                            esc(&why)
                        ))));
                        k = j + 2;
                        continue;
                    }
                };
                let text = match res.and_then(|r| heatmap_of(r, stem).map(|c| (r, c))) {
                    Some((res, controller)) => {
                        with_titles(res, &text, controller).ok_or_else(|| {
                            format!("charts/{stem}.svg: not the heatmap layout the page expects")
                        })?
                    }
                    None => text,
                };
                let body = legible(text.trim()).replacen(
                    "<svg ",
                    &format!("<svg role=\"img\" aria-label=\"{}\" ", esc(&alt)),
                    1,
                );
                out.push(Event::Html(CowStr::from(format!(
                    "<figure class=\"chart\">{body}<figcaption>{}</figcaption></figure>\n",
                    esc(&alt)
                ))));
                k = j + 2;
                continue;
            }
        }
        match &evs[k] {
            Event::Start(Tag::Heading {
                level,
                classes,
                attrs,
                ..
            }) => {
                let mut text = String::new();
                for e in &evs[k + 1..] {
                    match e {
                        Event::Text(t) | Event::Code(t) => text.push_str(t),
                        Event::End(TagEnd::Heading(_)) => break,
                        _ => {}
                    }
                }
                out.push(Event::Start(Tag::Heading {
                    level: *level,
                    id: Some(CowStr::from(slug(&text))),
                    classes: classes.clone(),
                    attrs: attrs.clone(),
                }));
            }
            // Any other image: its alternative text (the page loads nothing).
            Event::Start(Tag::Image { .. }) | Event::End(TagEnd::Image) => {}
            Event::Start(Tag::Link { dest_url, .. }) if !local_link(dest_url) => {
                let mut depth = 1;
                k += 1;
                while k < evs.len() {
                    match &evs[k] {
                        Event::Start(Tag::Link { .. }) => depth += 1,
                        Event::End(TagEnd::Link) => {
                            depth -= 1;
                            if depth == 0 {
                                break;
                            }
                        }
                        e => out.push(e.clone()),
                    }
                    k += 1;
                }
            }
            Event::Start(Tag::Table(_)) => {
                out.push(Event::Html(CowStr::from("<div class=\"table-wrap\">")));
                out.push(evs[k].clone());
            }
            Event::End(TagEnd::Table) => {
                out.push(evs[k].clone());
                out.push(Event::Html(CowStr::from("</div>")));
            }
            e => out.push(e.clone()),
        }
        k += 1;
    }
    Ok(out)
}

/// Writes `report.html` into `dir` from the report's markdown `md` (with its charts in
/// `dir/charts/`).
pub fn write(res: &Results, md: &str, dir: &Path) -> Result<(), String> {
    let s = &res.study;
    let evs = events(Some(res), md, dir)?;
    let mut toc = contents(&evs);
    let mut body = String::new();
    pulldown_cmark::html::push_html(&mut body, evs.into_iter());
    // The side-by-side heatmaps and the table of every cell, after the md's "Per cell".
    let mut extra = String::new();
    if !s.sweep.is_empty() && s.sweep.len() <= 2 {
        extra.push_str("<h2 id=\"controllers-side-by-side\">Controllers side by side</h2>\n<p>Each statistic on one colour scale for every controller (viridis; grey: ∞, a quantile that reaches diverged runs), its value in each cell where it fits; the cells in proportion to the swept values. Over two axes, the white line is ρ = 1 of the linear loop and the dashed pink line outlines the cells shown not to fail, as on the charts. Hover over a cell for its numbers: failure probability and p50/p95 of ub with their 95 % intervals, and its runs.</p>\n");
        for st in &side::STATS {
            let _ = write!(
                extra,
                "<h3 id=\"{}\">{}</h3>\n<figure class=\"side-by-side\">{}</figure>\n",
                slug(st.title),
                esc(st.title),
                side::side_by_side(res, st)
            );
        }
    }
    let _ = write!(
        extra,
        "<h2 id=\"every-cell\">Every cell</h2>\n<p>Every sweep cell with every controller (click a header to sort; also in <a href=\"cells.csv\">cells.csv</a>).</p>\n{}",
        every_cell(s, &res.agg.cells)
    );
    let at = [
        "<h2 id=\"delay-margins",
        "<h2 id=\"what-distinguishes",
        "<h2 id=\"worst-runs",
    ]
    .iter()
    .find_map(|h| body.find(h))
    .or_else(|| body.find("<h2 id=\"charts"))
    .unwrap_or(body.len());
    body.insert_str(at, &extra);
    toc.insert(
        toc.iter()
            .position(|(id, _)| body.find(&format!("<h2 id=\"{id}\"")).unwrap_or(0) > at)
            .unwrap_or(toc.len()),
        ("every-cell".into(), "Every cell".into()),
    );
    if !s.sweep.is_empty() && s.sweep.len() <= 2 {
        let i = toc
            .iter()
            .position(|(id, _)| id == "every-cell")
            .unwrap_or(0);
        toc.insert(
            i,
            (
                "controllers-side-by-side".into(),
                "Controllers side by side".into(),
            ),
        );
    }
    let page = page(&s.name, &body, &toc);
    let path = dir.join("report.html");
    std::fs::write(&path, page).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

/// The table of contents of `evs`: every second-level heading's anchor and text.
fn contents(evs: &[Event]) -> Vec<(String, String)> {
    let mut toc = Vec::new();
    let mut in_h2 = None::<String>;
    for e in evs {
        match e {
            Event::Start(Tag::Heading {
                level: HeadingLevel::H2,
                id: Some(id),
                ..
            }) => in_h2 = Some(id.to_string()),
            Event::Text(t) | Event::Code(t) if in_h2.is_some() => {
                toc.push((in_h2.take().unwrap_or_default(), t.to_string()));
            }
            _ => {}
        }
    }
    toc
}

/// The whole page around `body` (the rendered markdown and extras) for study `name`: the
/// title, the contents `toc`, the styles and the sorting script.
fn page(name: &str, body: &str, toc: &[(String, String)]) -> String {
    // Tables the md made get the sorting too.
    let body = body.replace("<table>", "<table class=\"sortable\">");
    let mut page = String::new();
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>mc-study report: {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<main>\n",
        esc(name)
    );
    // The title first, then the contents.
    let (title, rest) = match body.find("</h1>") {
        Some(i) => body.split_at(i + 5),
        None => ("", body.as_str()),
    };
    page.push_str(title);
    page.push_str("\n<nav class=\"toc\" aria-label=\"Contents\"><strong>Contents</strong><ol>");
    for (id, text) in toc {
        let _ = write!(page, "<li><a href=\"#{id}\">{}</a></li>", esc(text));
    }
    page.push_str("</ol></nav>\n");
    page.push_str(rest);
    let _ = write!(
        page,
        "</main>\n<script>{SCRIPT}</script>\n</body>\n</html>\n"
    );
    page
}

/// Writes `report.html` into `dir` from a page's markdown `md` alone (with its charts in
/// `dir/charts/`): the page of a folder that is not a run's (`mc-study margin`'s).
pub fn write_page(name: &str, md: &str, dir: &Path) -> Result<(), String> {
    let evs = events(None, md, dir)?;
    let toc = contents(&evs);
    let mut body = String::new();
    pulldown_cmark::html::push_html(&mut body, evs.into_iter());
    let path = dir.join("report.html");
    std::fs::write(&path, page(name, &body, &toc))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}
