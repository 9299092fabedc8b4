//! The run report for a track engineer: one self-contained HTML file (no network, no map
//! tiles: the pictures are SVG drawn here, the table's sorting and filtering a few lines of
//! inline script). The route as a line with the alarms and the stretches not inspected; a
//! strip chart per rail by kilometre (or route chainage, or run chainage) with the coverage
//! behind the alarms; the alarms' table, sortable and filterable; the vehicle alarms; the
//! run's totals.

use crate::alarm::{Alarm, Rail};
use crate::coverage::{Inspection, Stretch, Summary};
use crate::journal::{Ack, EvidenceRow};
use crate::route::{metres_per_degree, GeoPoint, Route};
use crate::wheel::VehicleAlarm;
use base64::Engine;
use quick_xml::escape::escape;
use std::collections::HashMap;
use std::fmt::Write;

/// What a report shows.
pub struct ReportInput<'a> {
    /// The heading (e.g. the journal's file name).
    pub title: &'a str,
    /// Track alarms, each at its latest revision.
    pub alarms: &'a [Alarm],
    /// Vehicle alarms.
    pub vehicle: &'a [VehicleAlarm],
    /// What the runs inspected.
    pub coverage: &'a [Stretch],
    /// The crew's latest verdict per alarm id.
    pub verdicts: &'a HashMap<String, Ack>,
    /// The track map, if known.
    pub route: Option<&'a Route>,
    /// Runs' counters (the journal's, or a replay's summary), each with a heading, shown as
    /// they are.
    pub health: &'a [(String, serde_json::Map<String, serde_json::Value>)],
    /// The windows that raised each alarm, by alarm id (the journal's evidence).
    pub evidence: &'a HashMap<String, Vec<EvidenceRow>>,
}

/// A colour per track service state TSS1..TSS10 (Okabe–Ito and Tol: told apart with the
/// common colour-vision deficiencies).
const CLASS_COLOURS: [&str; 10] = [
    "#999999", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7",
    "#882255", "#44AA99",
];

fn state_colour(s: Inspection) -> &'static str {
    match s {
        Inspection::Inspected => "#d9eed9",
        Inspection::TooSlow => "#f3d9a6",
        Inspection::Degraded => "#f0b3b3",
        Inspection::NoPosition => "#c9c9c9",
        Inspection::NoData => "#7f7f7f",
    }
}

/// The axis the strip chart and the table place things by.
#[derive(Clone, Copy, PartialEq)]
enum Axis {
    /// The line's kilometres (the map gives `km_at_start`).
    Km,
    /// Route chainage, shown in km.
    Route,
    /// The run's own chainage, shown in km.
    Run,
}

impl Axis {
    fn of(alarms: &[Alarm], coverage: &[Stretch]) -> Axis {
        let all = |f: &dyn Fn(&Alarm) -> bool, g: &dyn Fn(&Stretch) -> bool| {
            (!alarms.is_empty() || !coverage.is_empty())
                && alarms.iter().all(f)
                && coverage.iter().all(g)
        };
        if all(&|a| a.km.is_some(), &|s| s.km_from.is_some()) {
            Axis::Km
        } else if all(&|a| a.route_chainage_m.is_some(), &|s| {
            s.route_from_m.is_some()
        }) {
            Axis::Route
        } else {
            Axis::Run
        }
    }

    fn label(self) -> &'static str {
        match self {
            Axis::Km => "km",
            Axis::Route => "along the map, km",
            Axis::Run => "along the run, km",
        }
    }

    fn alarm(self, a: &Alarm) -> f64 {
        match self {
            Axis::Km => a.km.unwrap_or(f64::NAN),
            Axis::Route => a.route_chainage_m.unwrap_or(f64::NAN) / 1000.0,
            Axis::Run => a.chainage_m / 1000.0,
        }
    }

    /// An extended defect's start and end on this axis, in order.
    fn alarm_extent(self, a: &Alarm) -> Option<(f64, f64)> {
        let (from, to) = match self {
            Axis::Run => (a.from_m?, a.to_m?),
            _ => {
                let at = a.route_chainage_m?;
                let k = self.alarm(a) * 1000.0;
                (k + a.route_from_m? - at, k + a.route_to_m? - at)
            }
        };
        Some((from.min(to) / 1000.0, from.max(to) / 1000.0))
    }

    fn stretch(self, s: &Stretch) -> (f64, f64) {
        let (a, b) = match self {
            Axis::Km => (s.km_from.unwrap_or(f64::NAN), s.km_to.unwrap_or(f64::NAN)),
            Axis::Route => (
                s.route_from_m.unwrap_or(f64::NAN) / 1000.0,
                s.route_to_m.unwrap_or(f64::NAN) / 1000.0,
            ),
            Axis::Run => (s.from_m / 1000.0, s.to_m / 1000.0),
        };
        (a.min(b), a.max(b))
    }

    /// The rail as the chart's lanes name it: the map's direction where there is a map.
    fn alarm_rail(self, a: &Alarm) -> Rail {
        match self {
            Axis::Run => a.rail,
            _ => a.route_rail.unwrap_or(a.rail),
        }
    }

    fn stretch_rail(self, s: &Stretch) -> Rail {
        match self {
            Axis::Run => s.rail,
            _ => s.route_rail.unwrap_or(s.rail),
        }
    }
}

/// The report as one HTML document.
pub fn html(r: &ReportInput) -> String {
    let axis = Axis::of(r.alarms, r.coverage);
    let mut h = String::new();
    let title = escape(r.title);
    let _ = write!(
        h,
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>axlewatch report: {title}</title>
<style>
body {{ font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #222; }}
h1 {{ font-size: 1.4em; }} h2 {{ font-size: 1.15em; margin-top: 1.6em; }}
table {{ border-collapse: collapse; }} td, th {{ padding: 2px 8px; border-bottom: 1px solid #ddd; text-align: left; white-space: nowrap; }}
th {{ cursor: pointer; background: #f4f4f4; position: sticky; top: 0; }}
td.n {{ text-align: right; font-variant-numeric: tabular-nums; }}
img.evidence {{ image-rendering: pixelated; width: 128px; height: 68px; margin-right: 4px; vertical-align: top; }}
figure {{ display: inline-block; margin: 0 6px 0 0; }} figcaption {{ font-size: 0.8em; color: #555; }}
.swatch {{ display: inline-block; width: 0.9em; height: 0.9em; border: 1px solid #666; vertical-align: -0.1em; }}
.scroll {{ overflow-x: auto; }} .note {{ color: #555; }}
</style></head>
<body>
<h1>axlewatch report: {title}</h1>
<p class="note">Alarms of a track-defect detector trained and validated on simulated data only: each is a place to inspect, not a verdict.
{} track alarms, {} vehicle alarms. {}</p>
"#,
        r.alarms.len(),
        r.vehicle.len(),
        escape(Summary::of(r.coverage).to_string()),
    );
    h.push_str("<h2>Route</h2>\n");
    h.push_str(&route_svg(r));
    let _ = write!(
        h,
        "<h2>Strip chart by rail ({})</h2>\n<div class=\"scroll\">{}</div>\n{}",
        axis.label(),
        strip_svg(r, axis),
        legend()
    );
    h.push_str(&alarm_table(r, axis));
    h.push_str(&vehicle_table(r));
    h.push_str(&health_table(r, axis));
    h.push_str(SCRIPT);
    h.push_str("</body></html>\n");
    h
}

fn legend() -> String {
    let mut h = String::from("<p class=\"note\">");
    for s in [
        Inspection::Inspected,
        Inspection::TooSlow,
        Inspection::Degraded,
        Inspection::NoPosition,
        Inspection::NoData,
    ] {
        let _ = write!(
            h,
            "<span class=\"swatch\" style=\"background:{}\"></span> {} &nbsp; ",
            state_colour(s),
            s.name().replace('_', " ")
        );
    }
    h.push_str("(behind the alarms: what was inspected — no alarm where a rail was not inspected says nothing). Alarms by class: ");
    for (k, c) in CLASS_COLOURS.iter().enumerate().skip(1) {
        let _ = write!(
            h,
            "<span class=\"swatch\" style=\"background:{c}\"></span> TSS{} ",
            k + 1
        );
    }
    h.push_str("</p>\n");
    h
}

/// The route (or, without a map, the alarms' own positions) as a line in local metres, the
/// stretches not inspected over it, the alarms as dots.
fn route_svg(r: &ReportInput) -> String {
    let (w, hgt, pad) = (900.0, 420.0, 20.0);
    let mut line: Vec<GeoPoint> = Vec::new();
    if let Some(route) = r.route {
        let n = ((route.length_m() / 10.0).ceil() as usize).clamp(2, 20_000);
        line = (0..=n)
            .map(|i| route.position(route.length_m() * i as f64 / n as f64))
            .collect();
    }
    let dots: Vec<(GeoPoint, &Alarm)> = r
        .alarms
        .iter()
        .filter(|a| a.lat.is_finite() && a.lon.is_finite())
        .map(|a| {
            (
                GeoPoint {
                    lat: a.lat,
                    lon: a.lon,
                },
                a,
            )
        })
        .collect();
    let all: Vec<GeoPoint> = line
        .iter()
        .copied()
        .chain(dots.iter().map(|d| d.0))
        .collect();
    if all.is_empty() {
        return "<p class=\"note\">No position: no track map and no alarm with a GNSS fix.</p>\n"
            .into();
    }
    let lat0 = all.iter().map(|p| p.lat).sum::<f64>() / all.len() as f64;
    let (mlat, mlon) = metres_per_degree(lat0);
    let xy = |p: &GeoPoint| (p.lon * mlon, p.lat * mlat);
    let pts: Vec<(f64, f64)> = all.iter().map(xy).collect();
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let scale = ((w - 2.0 * pad) / (x1 - x0).max(1.0)).min((hgt - 2.0 * pad) / (y1 - y0).max(1.0));
    let px = |p: &GeoPoint| {
        let (x, y) = xy(p);
        (pad + (x - x0) * scale, hgt - pad - (y - y0) * scale)
    };
    let path = |ps: &[GeoPoint]| {
        ps.iter()
            .map(|p| {
                let (x, y) = px(p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{hgt}\" viewBox=\"0 0 {w} {hgt}\" role=\"img\" aria-label=\"route with alarms\">\n"
    );
    if !line.is_empty() {
        let _ = writeln!(
            s,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"#444\" stroke-width=\"3\"/>",
            path(&line)
        );
    }
    if let Some(route) = r.route {
        for st in r
            .coverage
            .iter()
            .filter(|c| c.state != Inspection::Inspected)
        {
            let (Some(a), Some(b)) = (st.route_from_m, st.route_to_m) else {
                continue;
            };
            let (a, b) = (a.min(b), a.max(b));
            let n = (((b - a) / 5.0).ceil() as usize).clamp(1, 2000);
            let part: Vec<GeoPoint> = (0..=n)
                .map(|i| route.position(a + (b - a) * i as f64 / n as f64))
                .collect();
            let _ = writeln!(
                s,
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"7\" opacity=\"0.9\"><title>{} rail {:.1}–{:.1} m: {}</title></polyline>",
                path(&part),
                state_colour(st.state),
                st.route_rail.unwrap_or(st.rail).name(),
                a,
                b,
                st.state.name().replace('_', " ")
            );
        }
    }
    for (p, a) in &dots {
        let (x, y) = px(p);
        let _ = writeln!(
            s,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"5\" fill=\"{}\" stroke=\"#000\"><title>TSS{} {} — {}</title></circle>",
            CLASS_COLOURS[(a.tss.clamp(1, 10) - 1) as usize],
            a.tss,
            escape(&a.class),
            escape(&a.id)
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Two lanes (left, right rail), the coverage as bands, the alarms as marks.
fn strip_svg(r: &ReportInput, axis: Axis) -> String {
    let xs: Vec<f64> = r
        .alarms
        .iter()
        .map(|a| axis.alarm(a))
        .chain(r.coverage.iter().flat_map(|c| {
            let (a, b) = axis.stretch(c);
            [a, b]
        }))
        .filter(|x| x.is_finite())
        .collect();
    if xs.is_empty() {
        return "<p class=\"note\">Nothing to chart.</p>".into();
    }
    let (k0, k1) = xs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(*x), b.max(*x)));
    let span = (k1 - k0).max(0.01);
    let (left, lane_h, gap, top) = (60.0, 50.0, 16.0, 10.0);
    let px_per_km = (1100.0 / span).max(120.0);
    let w = left + span * px_per_km + 30.0;
    let hgt = top + 2.0 * lane_h + gap + 40.0;
    let x = |k: f64| left + (k - k0) * px_per_km;
    let lane_y = |rail: Rail| {
        top + if rail == Rail::Left {
            0.0
        } else {
            lane_h + gap
        }
    };
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{hgt:.0}\" role=\"img\" aria-label=\"strip chart\">\n"
    );
    for rail in [Rail::Left, Rail::Right] {
        let y = lane_y(rail);
        let _ = writeln!(
            s,
            "<text x=\"4\" y=\"{:.0}\" font-size=\"12\">{}</text><rect x=\"{left}\" y=\"{y}\" width=\"{:.1}\" height=\"{lane_h}\" fill=\"none\" stroke=\"#999\"/>",
            y + lane_h / 2.0 + 4.0,
            rail.name(),
            span * px_per_km
        );
    }
    for c in r.coverage {
        let (a, b) = axis.stretch(c);
        if !(a.is_finite() && b.is_finite()) {
            continue;
        }
        let _ = writeln!(
            s,
            "<rect x=\"{:.2}\" y=\"{}\" width=\"{:.2}\" height=\"{lane_h}\" fill=\"{}\"><title>{} {:.3}–{:.3}</title></rect>",
            x(a),
            lane_y(axis.stretch_rail(c)),
            ((b - a) * px_per_km).max(0.5),
            state_colour(c.state),
            c.state.name().replace('_', " "),
            a,
            b
        );
    }
    for a in r.alarms {
        let k = axis.alarm(a);
        if !k.is_finite() {
            continue;
        }
        let y = lane_y(axis.alarm_rail(a));
        // A point defect is a tick; an extended one spans its extent.
        let (x0, width) = match axis.alarm_extent(a) {
            Some((f, t)) => (x(f), ((t - f) * px_per_km).max(4.0)),
            None => (x(k) - 2.0, 4.0),
        };
        let _ = writeln!(
            s,
            "<rect x=\"{:.2}\" y=\"{:.1}\" width=\"{width:.2}\" height=\"{:.1}\" fill=\"{}\" stroke=\"#000\" stroke-width=\"0.5\"><title>TSS{} {} at {k:.4}, confidence {:.2}</title></rect>",
            x0,
            y + 4.0,
            lane_h - 8.0,
            CLASS_COLOURS[(a.tss.clamp(1, 10) - 1) as usize],
            a.tss,
            escape(&a.class),
            a.confidence
        );
    }
    // Ticks: a round step giving ~10 of them.
    let raw = span / 10.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let y = top + 2.0 * lane_h + gap;
    let mut t = (k0 / step).ceil() * step;
    while t <= k1 + 1e-9 {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.1}\" x2=\"{0:.1}\" y1=\"{y}\" y2=\"{1}\" stroke=\"#666\"/><text x=\"{0:.1}\" y=\"{2}\" font-size=\"11\" text-anchor=\"middle\">{3}</text>",
            x(t),
            y + 5.0,
            y + 18.0,
            fmt_tick(t, step)
        );
        t += step;
    }
    s.push_str("</svg>\n");
    s
}

fn fmt_tick(t: f64, step: f64) -> String {
    let digits = (-step.log10().floor()).max(0.0) as usize;
    format!("{t:.digits$}")
}

fn alarm_table(r: &ReportInput, axis: Axis) -> String {
    let mut h = String::from(
        "<h2>Track alarms</h2>\n<p><label>Filter <input id=\"filter\" type=\"search\" placeholder=\"class, rail, verdict …\"></label> \
         <label>Class <select id=\"class\"><option value=\"\">all</option>",
    );
    for k in 2..=10 {
        let _ = write!(h, "<option value=\"TSS{k}\">TSS{k}</option>");
    }
    let _ = write!(
        h,
        "</select></label> <span id=\"shown\"></span></p>\n<table id=\"alarms\"><thead><tr>\
         <th data-type=\"text\">class</th><th data-type=\"num\">{}</th><th data-type=\"text\">line / track</th>\
         <th data-type=\"text\">rail</th><th data-type=\"num\">extent m</th><th data-type=\"num\">severity dB</th><th data-type=\"num\">confidence</th><th data-type=\"text\">axles</th>\
         <th data-type=\"num\">±σ m</th><th data-type=\"num\">revision</th><th data-type=\"text\">verdict</th>\
         <th data-type=\"text\">time (UTC)</th><th data-type=\"text\">id</th><th data-type=\"text\">evidence</th></tr></thead><tbody>\n",
        axis.label()
    );
    for a in r.alarms {
        let k = axis.alarm(a);
        let verdict = r.verdicts.get(&a.id).map_or("", |v| v.verdict.name());
        let place = match (&a.line, &a.track) {
            (Some(l), Some(t)) => format!("{l} / {t}"),
            (Some(l), None) => l.clone(),
            (None, Some(t)) => format!("track {t}"),
            (None, None) => String::new(),
        };
        let _ = writeln!(
            h,
            "<tr data-class=\"TSS{}\"><td><span class=\"swatch\" style=\"background:{}\"></span> TSS{} {}</td>\
             <td class=\"n\">{}</td><td>{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{:.2}</td><td>{}</td><td class=\"n\">{:.2}</td>\
             <td class=\"n\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            a.tss,
            CLASS_COLOURS[(a.tss.clamp(1, 10) - 1) as usize],
            a.tss,
            escape(&a.class),
            if k.is_finite() { format!("{k:.4}") } else { String::new() },
            escape(&place),
            axis.alarm_rail(a).name(),
            a.from_m
                .zip(a.to_m)
                .map_or(String::new(), |(f, t)| format!("{:.1}", t - f)),
            a.severity_db.map_or(String::new(), |s| format!("{s:.1}")),
            a.confidence,
            a.axles
                .iter()
                .map(u8::to_string)
                .collect::<Vec<_>>()
                .join(" "),
            a.position_sigma_m,
            a.revision,
            verdict,
            escape(&a.time_utc),
            escape(&a.id),
            evidence_cell(r.evidence.get(&a.id).map_or(&[], Vec::as_slice)),
        );
    }
    h.push_str("</tbody></table>\n");
    h.push_str(
        "<p class=\"note\">Evidence: for each axle that saw the alarm, the window it was surest \
         in, as the model saw it — the wavelet power spectrum, 20 Hz at the bottom to 2 kHz at \
         the top (log), the window's 6.4 m from left to right in the direction of travel, \
         brighter is more power; the ticks mark where the defect was located.</p>\n",
    );
    h
}

/// The evidence images of one alarm, folded (a click opens them).
fn evidence_cell(rows: &[EvidenceRow]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let mut h = format!("<details><summary>{} windows</summary>", rows.len());
    for e in rows {
        let axle = e.channel / 2 + 1;
        let side = if e.channel % 2 == 0 { "left" } else { "right" };
        let _ = write!(
            h,
            "<figure><img class=\"evidence\" alt=\"axle {axle} {side}\" src=\"data:image/png;base64,{}\">\
             <figcaption>axle {axle} {side} · {:.1}–{:.1} m · TSS{} {:.2}</figcaption></figure>",
            base64::engine::general_purpose::STANDARD.encode(&e.png),
            e.start_m,
            e.end_m,
            e.tss,
            e.confidence
        );
    }
    h.push_str("</details>");
    h
}

fn vehicle_table(r: &ReportInput) -> String {
    let mut h = String::from("<h2>Vehicle alarms (the car's own wheels)</h2>\n");
    if r.vehicle.is_empty() {
        h.push_str("<p class=\"note\">None: no wheel found defective.</p>\n");
        return h;
    }
    h.push_str("<table id=\"vehicle\"><thead><tr><th>axle</th><th>side</th><th>defect</th><th>estimate</th><th>first seen (UTC)</th><th>confidence</th><th>verdict</th><th>id</th></tr></thead><tbody>\n");
    for v in r.vehicle {
        let estimate = match (v.order, v.amplitude_mm, v.impact_mps2) {
            (Some(o), Some(mm), _) => format!("order {o}, ~{mm:.2} mm"),
            (Some(o), None, _) => format!("order {o}"),
            (_, _, Some(i)) => format!("impact {i:.0} m/s²"),
            _ => String::new(),
        };
        let _ = writeln!(
            h,
            "<tr><td class=\"n\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"n\">{:.2}</td><td>{}</td><td>{}</td></tr>",
            v.axle,
            v.rail.name(),
            v.defect.name(),
            escape(&estimate),
            escape(axlewatch_wire::utc::rfc3339(v.first_seen_s)),
            v.confidence,
            r.verdicts.get(&v.id).map_or("", |a| a.verdict.name()),
            escape(&v.id)
        );
    }
    h.push_str("</tbody></table>\n");
    h
}

fn health_table(r: &ReportInput, axis: Axis) -> String {
    let mut h = String::from("<h2>The run's health</h2>\n<table id=\"health\"><tbody>\n");
    for rail in [Rail::Left, Rail::Right] {
        let (mut inspected, mut all) = (0.0, 0.0);
        for c in r.coverage.iter().filter(|c| axis.stretch_rail(c) == rail) {
            all += c.length_m() / 1000.0;
            if c.state == Inspection::Inspected {
                inspected += c.length_m() / 1000.0;
            }
        }
        let _ = writeln!(
            h,
            "<tr><td>{} rail inspected</td><td class=\"n\">{inspected:.2} of {all:.2} km</td></tr>",
            rail.name()
        );
    }
    h.push_str("</tbody></table>\n");
    for (heading, counters) in r.health {
        let _ = writeln!(
            h,
            "<h3>{}</h3>\n<table class=\"counters\"><tbody>",
            escape(heading)
        );
        for (k, v) in counters {
            if v.is_number() || v.is_string() || v.is_boolean() {
                let v = v.to_string();
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td class=\"n\">{}</td></tr>",
                    escape(k.replace('_', " ")),
                    escape(v.trim_matches('"'))
                );
            }
        }
        h.push_str("</tbody></table>\n");
    }
    h
}

/// Sorting by a header's click, filtering by text and class; the page marks itself rendered
/// (or the errors it met) on `<body>`, for the browser test.
const SCRIPT: &str = r#"<script>
(function () {
  const errors = [];
  window.addEventListener("error", e => { errors.push(String(e.message)); document.body.dataset.errors = errors.join(" | "); });
  const table = document.getElementById("alarms");
  const rows = Array.from(table.tBodies[0].rows);
  const filter = document.getElementById("filter"), cls = document.getElementById("class");
  const shown = document.getElementById("shown");
  function apply() {
    const q = filter.value.toLowerCase(), c = cls.value;
    let n = 0;
    for (const r of rows) {
      const ok = (!c || r.dataset.class === c) && (!q || r.textContent.toLowerCase().includes(q));
      r.hidden = !ok; n += ok;
    }
    shown.textContent = n + " of " + rows.length + " shown";
  }
  filter.addEventListener("input", apply); cls.addEventListener("change", apply);
  Array.from(table.tHead.rows[0].cells).forEach((th, i) => {
    th.addEventListener("click", () => {
      const num = th.dataset.type === "num", dir = th.dataset.dir === "asc" ? -1 : 1;
      th.dataset.dir = dir === 1 ? "asc" : "desc";
      const key = r => num ? parseFloat(r.cells[i].textContent) || 0 : r.cells[i].textContent;
      rows.sort((a, b) => (key(a) > key(b) ? 1 : key(a) < key(b) ? -1 : 0) * dir);
      for (const r of rows) table.tBodies[0].appendChild(r);
    });
  });
  apply();
  document.body.dataset.rendered = String(rows.length);
  window.addEventListener("load", () => {
    const imgs = Array.from(document.querySelectorAll("img.evidence"));
    document.body.dataset.evidence = String(imgs.filter(i => i.complete && i.naturalWidth > 0).length);
  });
})();
</script>
"#;

#[cfg(test)]
mod tests;
