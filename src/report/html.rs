//! `report.html`: the report as one static page — no script, no font or style from the
//! network, the pictures embedded as `data:` URIs — laid out for a phone's width (the text
//! wraps, pictures shrink to the width, wide tables scroll inside their own box) and for
//! print (tables unboxed, figures kept whole on a page).
//!
//! The page shows what `report.json` holds, rounded for reading (four significant digits);
//! the JSON and `components.csv` carry the full values.

use std::fmt::Write;

use super::{Picture, Report, name_of};
use crate::picture::palette::{material_colour, pair_colour};
use crate::stats::fmt_num;

/// The components listed on the page; `components.csv` lists them all.
pub const MAX_ROWS: usize = 200;

const STYLE: &str = r#"
*{box-sizing:border-box}
html{-webkit-text-size-adjust:100%;text-size-adjust:100%}
body{margin:0;font:16px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif;color:#1b1b1b;background:#fff;overflow-wrap:anywhere}
main{max-width:64rem;margin:0 auto;padding:0 12px 2rem}
h1{font-size:1.45rem;line-height:1.25;margin:1rem 0 .3rem}
h2{font-size:1.15rem;margin:2rem 0 .6rem;padding-bottom:.2rem;border-bottom:1px solid #ccc}
h3{font-size:1rem;margin:1.2rem 0 .4rem}
p{margin:.4rem 0}
.meta{color:#555;font-size:.9rem}
.scroll{overflow-x:auto;max-width:100%;margin:.4rem 0}
table{border-collapse:collapse;font-size:.875rem;font-variant-numeric:tabular-nums}
th,td{padding:.25rem .55rem;border-bottom:1px solid #e2e2e2;text-align:left;white-space:nowrap;vertical-align:top}
th{background:#f3f3f3;font-weight:600}

.sw{display:inline-block;width:.8em;height:.8em;margin-right:.35em;border:1px solid #0003;vertical-align:-.05em}
.cards{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(100%,10.5rem),1fr));gap:.6rem;margin:.6rem 0}
.card{border:1px solid #ddd;border-radius:6px;padding:.5rem .65rem}
.card b{display:block;font-size:1.15rem}
.card span{font-size:.8rem;color:#555}
.figs{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(100%,22rem),1fr));gap:1rem}
figure{margin:.6rem 0}
img{display:block;max-width:100%;height:auto;border:1px solid #ddd;image-rendering:auto}
figcaption{font-size:.85rem;color:#444;margin-top:.3rem}
dl{display:grid;grid-template-columns:minmax(8rem,max-content) minmax(0,1fr);gap:.15rem 1rem;margin:.4rem 0;font-size:.9rem}
dt{color:#555}
dd{margin:0}
@media (max-width:36rem){dl{display:block}dt{margin-top:.4rem}}
code{font-size:.85em;font-family:ui-monospace,"SFMono-Regular",Menlo,Consolas,monospace}
.warn{border-left:4px solid #c80;padding:.3rem .6rem;background:#fff7e6}
@media print{
  body{font-size:10.5pt}
  main{max-width:none;padding:0}
  .scroll{overflow:visible}
  table{font-size:8.5pt}
  th,td{white-space:normal}
  figure,tr,.card{break-inside:avoid}
  h2,h3{break-after:avoid}
  .figs{display:block}
  img{max-height:24cm;width:auto}
}
"#;

/// Text for HTML: `& < > "` escaped.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            c => o.push(c),
        }
    }
    o
}

fn num(v: f64) -> String {
    if v.is_finite() {
        fmt_num(v)
    } else {
        "–".to_string()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_string(), num)
}

/// A percentage, the sign kept with its number (a no-break space).
fn pct(v: f64) -> String {
    format!("{:.2}\u{a0}%", 100.0 * v)
}

fn triple(v: [f64; 3]) -> String {
    format!("{}, {}, {}", num(v[0]), num(v[1]), num(v[2]))
}

fn bytes(b: u64) -> String {
    if b >= 1 << 30 {
        format!("{:.2} GB", b as f64 / (1u64 << 30) as f64)
    } else {
        format!("{:.0} MB", b as f64 / (1u64 << 20) as f64)
    }
}

fn swatch(c: [u8; 3]) -> String {
    format!(
        "<span class=\"sw\" style=\"background:#{:02x}{:02x}{:02x}\"></span>",
        c[0], c[1], c[2]
    )
}

/// A table in its scroll box: `head` cells, then rows of cells (already HTML).
fn table(out: &mut String, head: &[&str], rows: &[Vec<String>]) {
    out.push_str("<div class=\"scroll\"><table><thead><tr>");
    for h in head {
        let _ = write!(out, "<th>{h}</th>");
    }
    out.push_str("</tr></thead><tbody>");
    for r in rows {
        out.push_str("<tr>");
        for c in r {
            let _ = write!(out, "<td>{c}</td>");
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table></div>\n");
}

fn card(out: &mut String, value: &str, label: &str) {
    let _ = write!(
        out,
        "<div class=\"card\"><b>{}</b><span>{}</span></div>",
        esc(value),
        esc(label)
    );
}

fn figure(out: &mut String, p: &Picture) {
    let _ = writeln!(
        out,
        "<figure id=\"{id}\"><img src=\"{src}\" width=\"{w}\" height=\"{h}\" alt=\"{alt}\"><figcaption><b>{title}.</b> {cap}</figcaption></figure>",
        id = esc(&p.id),
        src = p.data_uri(),
        w = p.width,
        h = p.height,
        alt = esc(&p.title),
        title = esc(&p.title),
        cap = esc(&p.caption),
    );
}

/// The page.
pub fn page(r: &Report, pictures: &[Picture]) -> String {
    let names: Vec<String> = r.materials.iter().map(|m| m.name.clone()).collect();
    let by_id = |id: &str| pictures.iter().find(|p| p.id == id);
    let mut o = String::with_capacity(1 << 16);
    let _ = write!(
        o,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{}</title><style>{STYLE}</style></head><body><main>\n",
        esc(&r.title)
    );
    let _ = write!(o, "<h1>{}</h1>\n<p class=\"meta\">", esc(&r.title));
    let _ = write!(
        o,
        "Mesh <code>{}</code>: {} vertices, {} triangles.",
        esc(&r.mesh.source),
        r.mesh.vertices,
        r.mesh.faces
    );
    if let Some(v) = &r.volume {
        let _ = write!(
            o,
            " Volume <code>{}</code>: {}×{}×{} voxels of {}, spacing {}.",
            esc(&v.path),
            v.dims[0],
            v.dims[1],
            v.dims[2],
            esc(&v.dtype),
            esc(&triple(v.spacing))
        );
    }
    let _ = writeln!(
        o,
        " Lengths in the volume's units (its spacing's), areas in units², volumes in units³. ctmesh {}.</p>",
        esc(&r.ctmesh)
    );
    for w in &r.warnings {
        let _ = writeln!(o, "<p class=\"warn\">{}</p>", esc(w));
    }

    // At a glance.
    o.push_str("<div class=\"cards\">");
    for m in &r.materials {
        let v = m.volume.map_or("–".to_string(), num);
        let f = m
            .volume_fraction
            .map_or(String::new(), |f| format!(" ({})", pct(f)));
        card(&mut o, &format!("{v}{f}"), &format!("{}: volume", m.name));
    }
    card(&mut o, &r.components.len().to_string(), "closed components");
    if let Some(c) = &r.iso50 {
        card(
            &mut o,
            &pct(c.differing_fraction),
            "of the surface differs from ISO50",
        );
        card(
            &mut o,
            &format!("{} voxel", num(c.distance_median_voxels)),
            "median distance to ISO50",
        );
    }
    o.push_str("</div>\n");

    // Materials.
    o.push_str("<h2 id=\"materials\">Materials</h2>\n");
    o.push_str(
        "<p>Each material's volume is enclosed by its closed surface (its interfaces, and its faces on the volume's box where it reaches it). Area is that whole surface; interface area its part between materials inside the volume.</p>\n",
    );
    let has_iso = r.iso50.is_some();
    let mut rows = Vec::new();
    for m in &r.materials {
        let mut row = vec![
            format!("{}{}", swatch(material_colour(m.index)), esc(&m.name)),
            match (m.value, m.tol) {
                (Some(v), Some(t)) => format!("{} ± {}", num(v), num(t)),
                _ => "–".into(),
            },
            opt(m.volume),
            m.volume_fraction.map_or("–".into(), pct),
            num(m.area),
            num(m.interface_area),
            opt(m.border_area),
            m.components.to_string(),
        ];
        if has_iso {
            row.push(opt(m.volume_iso50));
        }
        rows.push(row);
    }
    let mut head = vec![
        "material",
        "value ± tol",
        "volume",
        "of the box",
        "area",
        "interface area",
        "on the border",
        "components",
    ];
    if has_iso {
        head.push("volume by ISO50");
    }
    table(&mut o, &head, &rows);

    // Interfaces.
    o.push_str("<h2 id=\"interfaces\">Interfaces</h2>\n");
    let rows: Vec<Vec<String>> = r
        .interfaces
        .iter()
        .map(|i| {
            vec![
                format!(
                    "{}{} | {}",
                    swatch(pair_colour(i.indices[0], i.indices[1])),
                    esc(&i.materials[0]),
                    esc(&i.materials[1])
                ),
                num(i.area),
            ]
        })
        .collect();
    if rows.is_empty() {
        o.push_str("<p>The mesh has no interface.</p>\n");
    } else {
        table(&mut o, &["materials", "area"], &rows);
    }

    // Components.
    o.push_str("<h2 id=\"components\">Closed components</h2>\n");
    o.push_str(
        "<p>Each connected solid of one material, largest first: for a material inside another (pores in a casting, inclusions) the void and inclusion analysis. Volume excludes its cavities; area is its whole closed surface, cavities' walls and faces on the box included; the equivalent diameter is that of the ball of the same volume, sphericity the ball's area over the component's (1 for a ball). A component that touches the border is cut by the field of view.</p>\n",
    );
    let shown = r.components.len().min(MAX_ROWS);
    if r.components.len() > shown {
        let _ = writeln!(
            o,
            "<p>The {shown} largest of {} are listed; <code>components.csv</code> holds them all.</p>",
            r.components.len()
        );
    }
    let rows: Vec<Vec<String>> = r.components[..shown]
        .iter()
        .map(|c| {
            vec![
                c.id.to_string(),
                format!(
                    "{}{}{}",
                    swatch(material_colour(c.material_index)),
                    esc(&c.material),
                    if c.outside { " (outside)" } else { "" }
                ),
                num(c.volume),
                opt(c.volume_voxels),
                num(c.area),
                num(c.equivalent_diameter),
                opt(c.sphericity),
                esc(&triple(c.centroid)),
                esc(&format!("{} … {}", triple(c.bbox_min), triple(c.bbox_max))),
                c.cavities.to_string(),
                c.touches_border
                    .map_or("–", |b| if b { "yes" } else { "no" })
                    .to_string(),
            ]
        })
        .collect();
    table(
        &mut o,
        &[
            "#",
            "material",
            "volume",
            "voxels",
            "area",
            "eq. diameter",
            "sphericity",
            "centroid x, y, z",
            "bounding box",
            "cavities",
            "border",
        ],
        &rows,
    );

    // ISO50.
    o.push_str("<h2 id=\"iso50\">Against ISO50</h2>\n");
    match &r.iso50 {
        Some(c) => {
            o.push_str(
                "<p>The ISO50 surface of the same volume (the 50 % level between adjacent material values, what a threshold-based tool gives) against this mesh. A face differs when the nearest face of the other surface separates another pair of materials; where ISO50 puts a thin layer of a middle material between two others, this mesh's faces there differ, and ISO50's layer differs on both of its faces.</p>\n",
            );
            o.push_str("<dl>");
            let mut kv = |k: &str, v: String| {
                let _ = write!(o, "<dt>{}</dt><dd>{}</dd>", esc(k), esc(&v));
            };
            kv(
                "differing area, this mesh",
                format!(
                    "{} ({} of {})",
                    num(c.differing_area),
                    pct(c.differing_fraction),
                    num(c.area)
                ),
            );
            kv(
                "differing area, ISO50",
                format!(
                    "{} ({} of {})",
                    num(c.differing_area_iso50),
                    pct(c.differing_fraction_iso50),
                    num(c.area_iso50)
                ),
            );
            kv(
                "distance between the surfaces",
                format!(
                    "median {} ({} voxel), 95th percentile {} ({} voxel)",
                    num(c.distance_median),
                    num(c.distance_median_voxels),
                    num(c.distance_p95),
                    num(c.distance_p95_voxels)
                ),
            );
            kv(
                "no counterpart within the search radius",
                format!(
                    "{} (radius {})",
                    num(c.unmatched_area),
                    num(c.search_radius)
                ),
            );
            o.push_str("</dl>\n");
            let rows: Vec<Vec<String>> = c
                .pairs
                .iter()
                .map(|p| {
                    vec![
                        format!(
                            "{}{} | {}",
                            swatch(pair_colour(p.a, p.b)),
                            esc(&name_of(&names, p.a)),
                            esc(&name_of(&names, p.b))
                        ),
                        num(p.area),
                        num(p.area_iso50),
                        num(p.differing_area),
                        num(p.differing_area_iso50),
                    ]
                })
                .collect();
            table(
                &mut o,
                &[
                    "materials",
                    "area",
                    "area ISO50",
                    "differing",
                    "differing ISO50",
                ],
                &rows,
            );
            let diff: Vec<&Picture> = pictures
                .iter()
                .filter(|p| p.id.starts_with("differ"))
                .collect();
            if !diff.is_empty() {
                o.push_str("<div class=\"figs\">");
                for p in diff {
                    figure(&mut o, p);
                }
                o.push_str("</div>\n");
            }
        }
        None => {
            let _ = writeln!(
                o,
                "<p>{}</p>",
                esc(r.iso50_note.as_deref().unwrap_or("Not compared."))
            );
        }
    }

    // Accuracy against a truth.
    if let Some(a) = &r.accuracy {
        o.push_str("<h2 id=\"accuracy\">Against the truth</h2>\n");
        let _ = writeln!(
            o,
            "<p>The phantom's analytic truth (<code>{}</code>). Spurious area: the share of the interfaces farther than a voxel from every true interface; label accuracy: the share whose two materials are the truth's on either side within a voxel; vertex error: the distance of the vertices to the nearest true interface, in voxels; components: closed surfaces per material, mesh / truth.</p>",
            esc(&a.truth)
        );
        let row = |what: &str, f: &crate::phantom::accuracy::Figures| {
            vec![
                esc(what),
                num(f.median),
                num(f.p95),
                pct(f.spurious),
                pct(f.label_accuracy),
                esc(&f
                    .components
                    .iter()
                    .map(|(m, t)| format!("{m}/{t}"))
                    .collect::<Vec<_>>()
                    .join(" ")),
            ]
        };
        let mut rows = vec![row("this mesh", &a.job)];
        if let Some(i) = &a.iso50 {
            rows.push(row("ISO50", i));
        }
        table(
            &mut o,
            &[
                "surface",
                "median error",
                "p95 error",
                "spurious area",
                "label accuracy",
                "components",
            ],
            &rows,
        );
    }

    // Pictures.
    let views: Vec<&Picture> = ["slice-x", "slice-y", "slice-z", "render", "histogram"]
        .iter()
        .filter_map(|id| by_id(id))
        .collect();
    if !views.is_empty() {
        o.push_str("<h2 id=\"pictures\">Pictures</h2>\n<div class=\"figs\">");
        for p in views {
            figure(&mut o, p);
        }
        o.push_str("</div>\n");
    }

    // The job.
    if let Some(j) = &r.job {
        o.push_str("<h2 id=\"job\">The job</h2>\n<dl>");
        let mut kv = |k: &str, v: String| {
            let _ = write!(o, "<dt>{}</dt><dd>{}</dd>", esc(k), esc(&v));
        };
        kv("input", j.input.clone());
        if let Some(v) = &r.volume {
            kv(
                "header",
                format!(
                    "{}×{}×{} {}, spacing {}, origin {}",
                    v.dims[0],
                    v.dims[1],
                    v.dims[2],
                    v.dtype,
                    triple(v.spacing),
                    triple(v.origin)
                ),
            );
        }
        kv("method", j.method.clone());
        kv(
            "materials",
            j.materials
                .iter()
                .map(|m| format!("{}={}±{}", m.name, fmt_num(m.value), fmt_num(m.tol)))
                .collect::<Vec<_>>()
                .join("  "),
        );
        if let Some(e) = &j.edges {
            kv(
                "blur",
                format!(
                    "{} ({})",
                    e.sigma_voxels
                        .map_or("–".to_string(), |s| format!("σ = {} voxel", num(s))),
                    e.sigma_source
                ),
            );
            kv(
                "thresholds",
                format!("high {}, low {}", num(e.t_high), num(e.t_low)),
            );
            kv(
                "edge-points",
                format!("{} kept of {} candidates", e.kept, e.candidates),
            );
            kv(
                "graph-cut",
                format!(
                    "{} labels changed, energy {} → {}",
                    e.changed_by_graphcut,
                    num(e.energy_initial),
                    num(e.energy_final)
                ),
            );
        }
        kv(
            "mesh",
            format!("{} vertices, {} faces", j.mesh.vertices, j.mesh.faces),
        );
        kv(
            "time and memory",
            format!(
                "{} s on {} threads, peak resident memory {}",
                num(j.seconds),
                j.threads,
                bytes(j.peak_rss_bytes)
            ),
        );
        o.push_str("</dl>\n");
        let rows: Vec<Vec<String>> = j
            .stages
            .iter()
            .map(|s| {
                vec![
                    esc(&s.name),
                    format!("{} {}", s.units, esc(&s.unit)),
                    format!("{:.3}", s.seconds),
                    bytes(s.peak_rss_bytes),
                    bytes(s.peak_rss_anon_bytes),
                ]
            })
            .collect();
        o.push_str("<h3>Stages</h3>\n");
        table(
            &mut o,
            &["stage", "units", "seconds", "peak RSS", "of it anonymous"],
            &rows,
        );
        o.push_str("<h3>Parameters</h3>\n");
        let rows: Vec<Vec<String>> = j
            .parameters
            .iter()
            .map(|(k, v)| vec![format!("<code>{}</code>", esc(k)), esc(v)])
            .collect();
        table(&mut o, &["flag", "value"], &rows);
    }
    o.push_str(
        "<p class=\"meta\">Also in this folder: <code>report.json</code> (every figure, full precision; <code>docs/report.md</code> describes it) and <code>components.csv</code>.</p>\n",
    );
    o.push_str("</main></body></html>\n");
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped() {
        assert_eq!(esc("a<b & \"c\">"), "a&lt;b &amp; &quot;c&quot;&gt;");
    }
}
