//! The defects over HTTP, computed from the database at each request (read-only GETs):
//! `/defects.geojson`, `/defects.json`, `/vehicles.json`, `/status`, and `/` (a page
//! listing them).

use super::ingest::IngestReport;
use super::merge::MergeRules;
use super::store::{Database, Store};
use crate::shutdown::Shutdown;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the server reads.
pub struct Served {
    /// The database.
    pub db: Database,
    /// How sightings merge.
    pub rules: MergeRules,
    /// The ingest's counts.
    pub ingest: Arc<Mutex<IngestReport>>,
}

/// Binds `addr` (an error naming it when it cannot) and answers on a thread of its own until
/// the shutdown.
pub fn serve(
    addr: &str,
    served: Served,
    stop: Shutdown,
) -> Result<std::thread::JoinHandle<()>, String> {
    let server = tiny_http::Server::http(addr)
        .map_err(|e| format!("office.http {addr}: cannot listen: {e}"))?;
    tracing::info!(%addr, "serving the defects over HTTP");
    Ok(std::thread::spawn(move || {
        while !stop.is_requested() {
            match server.recv_timeout(Duration::from_millis(200)) {
                Ok(Some(rq)) => answer(rq, &served),
                Ok(None) => {}
                Err(e) => {
                    tracing::warn!("HTTP: {e}");
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
    }))
}

fn answer(rq: tiny_http::Request, s: &Served) {
    let _span = tracing::info_span!("http", url = %rq.url()).entered();
    let (status, kind, body) = if *rq.method() != tiny_http::Method::Get {
        (405, "text/plain", "only GET\n".to_string())
    } else {
        match page(rq.url().split('?').next().unwrap_or(""), s) {
            Ok(Some((kind, body))) => (200, kind, body),
            Ok(None) => (404, "text/plain", format!("no page {}\n", rq.url())),
            Err(e) => {
                tracing::error!("HTTP {}: {e}", rq.url());
                (500, "text/plain", format!("{e}\n"))
            }
        }
    };
    let header = tiny_http::Header::from_bytes("Content-Type", kind).expect("a valid header");
    let r = tiny_http::Response::from_string(body)
        .with_status_code(status)
        .with_header(header);
    if let Err(e) = rq.respond(r) {
        tracing::debug!("HTTP: the client left: {e}");
    }
}

fn page(path: &str, s: &Served) -> Result<Option<(&'static str, String)>, String> {
    let db = || Store::open(&s.db).map_err(|e| e.to_string());
    let defects = || super::defects_in(&mut db()?, &s.rules).map_err(|e| e.to_string());
    Ok(Some(match path {
        "/defects.geojson" => (
            "application/geo+json",
            super::defects_geojson(&defects()?).to_string(),
        ),
        "/defects.json" => (
            "application/json",
            serde_json::Value::Array(
                defects()?
                    .iter()
                    .map(|d| super::defect_json(d).into())
                    .collect(),
            )
            .to_string(),
        ),
        "/vehicles.json" => (
            "application/json",
            serde_json::to_string(
                &db()?
                    .vehicle_alarms()
                    .map_err(|e| e.to_string())?
                    .into_iter()
                    .map(|(train, v)| serde_json::json!({ "train": train, "alarm": v }))
                    .collect::<Vec<_>>(),
            )
            .expect("vehicle alarms serialise"),
        ),
        "/status" => (
            "application/json",
            serde_json::json!({
                "ingest": *s.ingest.lock().expect("report lock"),
                "database": db()?.counts().map_err(|e| e.to_string())?,
            })
            .to_string(),
        ),
        "/" => ("text/html; charset=utf-8", index(&defects()?)),
        _ => return Ok(None),
    }))
}

/// A page a maintenance planner reads: every defect, worst state first.
fn index(defects: &[super::merge::Defect]) -> String {
    use super::merge::DefectState;
    let esc = |t: &str| {
        t.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
    };
    let mut rows: Vec<&super::merge::Defect> = defects.iter().collect();
    let rank = |s: DefectState| match s {
        DefectState::Confirmed => 0,
        DefectState::Suspected => 1,
        DefectState::Cleared => 2,
    };
    rows.sort_by(|a, b| {
        rank(a.state)
            .cmp(&rank(b.state))
            .then(a.line.cmp(&b.line))
            .then(a.track.cmp(&b.track))
            .then(a.route_chainage_m.total_cmp(&b.route_chainage_m))
    });
    let mut h = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>axlewatch: track defects</title>\
         <style>body{font-family:sans-serif}table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}</style>\
         </head><body><h1>Track defects from every pass</h1>\
         <p><a href=\"/defects.geojson\">GeoJSON</a> · <a href=\"/defects.json\">JSON</a> · <a href=\"/vehicles.json\">vehicle alarms</a> · <a href=\"/status\">status</a></p>\
         <table><tr><th>state</th><th>line</th><th>track</th><th>rail</th><th>route chainage (m)</th><th>± σ (m)</th>\
         <th>class</th><th>passes seen / covered</th><th>last severity (dB)</th><th>growth (dB/month)</th><th>last seen</th></tr>",
    );
    for d in rows {
        let last = d.severity_by_pass.last().and_then(|p| p.severity_db);
        h.push_str(&format!(
            "<tr><td>{:?}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{:.2}</td><td>TSS{} {}</td><td>{} / {}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            d.state,
            esc(&d.line),
            esc(&d.track),
            d.rail.name(),
            d.route_chainage_m,
            d.sigma_m,
            d.tss,
            esc(&d.class),
            d.passes_seen,
            d.passes_covered,
            last.map(|s| format!("{s:.1}")).unwrap_or_default(),
            match (d.growth_db_per_month, d.growth_sigma_db_per_month) {
                (Some(g), Some(e)) => format!("{g:+.2} ± {e:.2}"),
                (Some(g), None) => format!("{g:+.2}"),
                _ => String::new(),
            },
            axlewatch_wire::utc::rfc3339(d.last_seen_s),
        ));
    }
    h.push_str("</table></body></html>\n");
    h
}
