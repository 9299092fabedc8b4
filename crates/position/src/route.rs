//! The route: the track's geometry as a WGS-84 polyline whose length along it is the route's
//! chainage (what an infrastructure register exports). With it the daemon places every
//! position on the track at its fused chainage, instead of on the GNSS fixes, whose own error
//! (metres, correlated over tens of seconds) no filter removes.

use axlewatch_wire::input::{read_text, InputError};
use geojson::{Feature, FeatureCollection, GeoJson, Geometry, GeometryValue, JsonObject, Position};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// WGS-84 semi-major axis.
const A_M: f64 = 6_378_137.0;
/// WGS-84 first eccentricity squared.
const E2: f64 = 6.694_379_990_14e-3;
/// Largest route file read (a LineString of ~200 000 vertices).
const MAX_ROUTE_BYTES: u64 = 16 << 20;

/// A WGS-84 position in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GeoPoint {
    /// Latitude, degrees north.
    pub lat: f64,
    /// Longitude, degrees east.
    pub lon: f64,
}

/// Why a route could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RouteError {
    /// The file could not be read.
    #[error("cannot read route {0}")]
    Input(#[from] InputError),
    /// The file is not GeoJSON.
    #[error("route {path}: not GeoJSON: {source}")]
    GeoJson {
        /// The file.
        path: String,
        /// What the GeoJSON reader found.
        source: geojson::Error,
    },
    /// The file is GeoJSON but not a LineString with at least two distinct positions (or a
    /// landmark is not one).
    #[error("route {path}: {reason}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// Metres per degree of latitude and longitude at a latitude (WGS-84 ellipsoidal radii).
pub fn metres_per_degree(lat_deg: f64) -> (f64, f64) {
    let phi = lat_deg.to_radians();
    let s2 = phi.sin().powi(2);
    let n = A_M / (1.0 - E2 * s2).sqrt();
    let m = A_M * (1.0 - E2) / (1.0 - E2 * s2).powf(1.5);
    (m.to_radians(), (n * phi.cos()).to_radians())
}

/// A route: a polyline with cumulative chainage, the known assets along it and where it is in
/// the railway's own terms.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    points: Vec<GeoPoint>,
    chainage_m: Vec<f64>,
    landmarks: Vec<Landmark>,
    location: LineLocation,
}

/// Where the map's line lies in the railway's terms: the properties `line`, `track` and
/// `km_at_start` of its LineString feature, each optional. The kilometres are taken to grow
/// in the map's direction (draw the map the way the kilometre posts count up).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineLocation {
    /// The line's name or number, as the infrastructure register writes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<String>,
    /// The track of that line (e.g. "1", "2", "up").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<String>,
    /// The line's kilometre at the map's first vertex.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub km_at_start: Option<f64>,
}

impl LineLocation {
    /// Whether the map says nothing of where it is.
    pub fn is_empty(&self) -> bool {
        *self == LineLocation::default()
    }

    /// The line's kilometre at `route_chainage_m` along the map, when the map gives one.
    pub fn km(&self, route_chainage_m: f64) -> Option<f64> {
        self.km_at_start.map(|k| k + route_chainage_m / 1000.0)
    }

    /// Reads the properties of the map's LineString feature (others are ignored).
    fn of_properties(p: Option<&JsonObject>) -> Result<LineLocation, String> {
        let Some(p) = p else {
            return Ok(LineLocation::default());
        };
        // A track is often numbered: "1" and 1 are the same track.
        let name = |key: &str| -> Result<Option<String>, String> {
            match p.get(key) {
                None | Some(serde_json::Value::Null) => Ok(None),
                Some(serde_json::Value::String(s)) if !s.trim().is_empty() => Ok(Some(s.clone())),
                Some(serde_json::Value::Number(n)) => Ok(Some(n.to_string())),
                Some(v) => Err(format!(
                    "the LineString's {key} {v} is not a name (a non-empty string or a number)"
                )),
            }
        };
        let km_at_start = match p.get("km_at_start") {
            None | Some(serde_json::Value::Null) => None,
            Some(v) => Some(v.as_f64().filter(|k| k.is_finite()).ok_or_else(|| {
                format!("the LineString's km_at_start {v} is not a number of kilometres")
            })?),
        };
        Ok(LineLocation {
            line: name("line")?,
            track: name("track")?,
            km_at_start,
        })
    }

    fn to_properties(&self) -> JsonObject {
        match serde_json::to_value(self).expect("a location serialises") {
            serde_json::Value::Object(o) => o,
            _ => unreachable!("a struct serialises to an object"),
        }
    }
}

/// What a landmark of the track map is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkKind {
    /// A rail weld.
    Weld,
    /// A rail joint (fishplated or insulated).
    Joint,
    /// A turnout (listed; not used for positioning yet).
    Turnout,
    /// A platform's stopping point (listed; not used for positioning yet).
    PlatformStop,
}

/// A known asset on the track map: a GeoJSON Point feature with properties `kind` and
/// `route_chainage_m` (when absent, the point's projection onto the line).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// What it is.
    pub kind: LandmarkKind,
    /// Where it is along the route.
    pub route_chainage_m: f64,
}

impl Route {
    /// A straight route of `length_m` from `origin` on a heading (degrees from north): a
    /// chord whose length, measured as [`Route::from_geojson`] measures it (metres per degree
    /// at its mid-latitude), is `length_m` — so the route written out and read back places
    /// every chainage where this one does.
    pub fn straight(origin: GeoPoint, heading_deg: f64, length_m: f64) -> Route {
        let h = heading_deg.to_radians();
        let mut end = origin;
        // Metres per degree vary with latitude (~1e-4 over 3 km at 31°): converge on the
        // mid-latitude's.
        for _ in 0..4 {
            let (mlat, mlon) = metres_per_degree(0.5 * (origin.lat + end.lat));
            end = GeoPoint {
                lat: origin.lat + length_m * h.cos() / mlat,
                lon: origin.lon + length_m * h.sin() / mlon,
            };
        }
        Route {
            points: vec![origin, end],
            chainage_m: vec![0.0, length_m],
            landmarks: Vec::new(),
            location: LineLocation::default(),
        }
    }

    /// The route with these landmarks (kept in chainage order).
    pub fn with_landmarks(mut self, mut landmarks: Vec<Landmark>) -> Route {
        landmarks.sort_by(|a, b| a.route_chainage_m.total_cmp(&b.route_chainage_m));
        self.landmarks = landmarks;
        self
    }

    /// The known assets along the route, in chainage order.
    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// The route placed on a railway line.
    pub fn with_location(mut self, location: LineLocation) -> Route {
        self.location = location;
        self
    }

    /// Where the route lies in the railway's terms (empty when the map does not say).
    pub fn location(&self) -> &LineLocation {
        &self.location
    }

    /// Reads a GeoJSON LineString (bare, a Feature, or the first LineString feature of a
    /// FeatureCollection, whose Point features with a `kind` are its landmarks); positions
    /// are `[lon, lat]` (RFC 7946).
    pub fn from_geojson(path: &Path) -> Result<Route, RouteError> {
        let text = read_text(path, MAX_ROUTE_BYTES)?;
        let geojson: GeoJson = text.parse().map_err(|source| RouteError::GeoJson {
            path: path.display().to_string(),
            source,
        })?;
        Route::from_features(geojson).map_err(|reason| RouteError::Format {
            path: path.display().to_string(),
            reason,
        })
    }

    fn from_features(geojson: GeoJson) -> Result<Route, String> {
        let features = match geojson {
            GeoJson::FeatureCollection(c) => c.features,
            GeoJson::Feature(f) => vec![f],
            GeoJson::Geometry(g) => vec![Feature {
                geometry: Some(g),
                ..Feature::default()
            }],
        };
        let (coords, line_properties) = features
            .iter()
            .find_map(|f| match value(f) {
                Some(GeometryValue::LineString { coordinates }) => {
                    Some((coordinates, f.properties.as_ref()))
                }
                _ => None,
            })
            .ok_or("expected a LineString geometry")?;
        let location = LineLocation::of_properties(line_properties)?;
        let mut points = Vec::with_capacity(coords.len());
        for (i, c) in coords.iter().enumerate() {
            points.push(
                position(c)
                    .ok_or_else(|| format!("coordinates[{i}] is not a [lon, lat] position"))?,
            );
        }
        let route = Route::through(points)?;
        if route.length_m() <= 0.0 {
            return Err("the LineString has length 0".into());
        }
        let mut landmarks = Vec::new();
        for (i, f) in features.iter().enumerate() {
            let Some(GeometryValue::Point { coordinates }) = value(f) else {
                continue;
            };
            let Some(kind) = f.property("kind") else {
                continue;
            };
            let kind: LandmarkKind = serde_json::from_value(kind.clone()).map_err(|_| {
                format!(
                    "features[{i}]: kind {kind} is not one of weld, joint, turnout, platform_stop"
                )
            })?;
            let route_chainage_m = match f.property("route_chainage_m") {
                Some(c) => c
                    .as_f64()
                    .filter(|c| (0.0..=route.length_m()).contains(c))
                    .ok_or_else(|| {
                        format!(
                            "features[{i}]: route_chainage_m {c} is not a chainage on the line (0 to {:.1} m)",
                            route.length_m()
                        )
                    })?,
                None => {
                    let p = position(coordinates)
                        .ok_or_else(|| format!("features[{i}] is not a [lon, lat] point"))?;
                    route.project(p).0
                }
            };
            landmarks.push(Landmark {
                kind,
                route_chainage_m,
            });
        }
        Ok(route.with_landmarks(landmarks).with_location(location))
    }

    /// The route through `points` in order.
    fn through(points: Vec<GeoPoint>) -> Result<Route, String> {
        if points.len() < 2 {
            return Err("a LineString needs at least two positions".into());
        }
        let mut chainage_m = vec![0.0];
        for w in points.windows(2) {
            let (mlat, mlon) = metres_per_degree(0.5 * (w[0].lat + w[1].lat));
            let d = ((w[1].lat - w[0].lat) * mlat).hypot((w[1].lon - w[0].lon) * mlon);
            chainage_m.push(chainage_m.last().expect("non-empty") + d);
        }
        Ok(Route {
            points,
            chainage_m,
            landmarks: Vec::new(),
            location: LineLocation::default(),
        })
    }

    /// The route's first `length_m` run the other way: chainage 0 of the result is chainage
    /// `length_m` here, and chainage c of the result is `length_m − c` here (the landmarks
    /// and the railway location are left behind: kilometres would count down).
    pub fn reversed(&self, length_m: f64) -> Route {
        let mut points = vec![self.position(length_m)];
        let mut chainage_m = vec![0.0];
        for (p, c) in self.points.iter().zip(&self.chainage_m).rev() {
            if *c < length_m {
                points.push(*p);
                chainage_m.push(length_m - c);
            }
        }
        Route {
            points,
            chainage_m,
            landmarks: Vec::new(),
            location: LineLocation::default(),
        }
    }

    /// Length along the route.
    pub fn length_m(&self) -> f64 {
        *self.chainage_m.last().expect("at least two points")
    }

    /// Position at a route chainage. Beyond either end the end segment is extended (a train
    /// that overruns the mapped route is still placed on its line, not pinned to the end).
    pub fn position(&self, chainage_m: f64) -> GeoPoint {
        let n = self.points.len();
        let k = self
            .chainage_m
            .partition_point(|&c| c <= chainage_m)
            .clamp(1, n - 1);
        let (c0, c1) = (self.chainage_m[k - 1], self.chainage_m[k]);
        let t = (chainage_m - c0) / (c1 - c0).max(1e-9);
        let (a, b) = (self.points[k - 1], self.points[k]);
        GeoPoint {
            lat: a.lat + t * (b.lat - a.lat),
            lon: a.lon + t * (b.lon - a.lon),
        }
    }

    /// The part of the route from chainage `from_m` to `to_m` (from_m < to_m, both on the
    /// route), as a GeoJSON LineString (a Feature with its [`LineLocation`] as properties
    /// where it has one): chainage 0 of the result is `from_m` here.
    pub fn to_geojson(&self, from_m: f64, to_m: f64) -> String {
        if self.location.is_empty() {
            return GeoJson::from(self.line_geometry(from_m, to_m)).to_string();
        }
        GeoJson::from(self.line_feature(from_m, to_m)).to_string()
    }

    fn line_feature(&self, from_m: f64, to_m: f64) -> Feature {
        let mut location = self.location.clone();
        location.km_at_start = location.km(from_m);
        Feature {
            geometry: Some(self.line_geometry(from_m, to_m)),
            properties: Some(location.to_properties()),
            ..Feature::default()
        }
    }

    fn line_geometry(&self, from_m: f64, to_m: f64) -> Geometry {
        let mut pts = vec![self.position(from_m)];
        for (p, &c) in self.points.iter().zip(&self.chainage_m) {
            if c > from_m && c < to_m {
                pts.push(*p);
            }
        }
        pts.push(self.position(to_m));
        Geometry::new(GeometryValue::new_line_string(
            pts.iter().map(|p| [p.lon, p.lat]),
        ))
    }

    /// The same part as a map with `landmarks` (route chainage here): a FeatureCollection of
    /// the LineString and one Point feature per landmark within the part, its
    /// `route_chainage_m` counted from `from_m`.
    pub fn to_geojson_map(&self, from_m: f64, to_m: f64, landmarks: &[Landmark]) -> String {
        let mut features = vec![self.line_feature(from_m, to_m)];
        for l in landmarks
            .iter()
            .filter(|l| (from_m..=to_m).contains(&l.route_chainage_m))
        {
            let p = self.position(l.route_chainage_m);
            let mut properties = JsonObject::new();
            properties.insert("kind".into(), serde_json::json!(l.kind));
            properties.insert(
                "route_chainage_m".into(),
                serde_json::json!(l.route_chainage_m - from_m),
            );
            features.push(Feature {
                geometry: Some(Geometry::new(GeometryValue::new_point([p.lon, p.lat]))),
                properties: Some(properties),
                ..Feature::default()
            });
        }
        GeoJson::from(FeatureCollection::new(features)).to_string()
    }
}

/// A feature's geometry.
fn value(f: &Feature) -> Option<&GeometryValue> {
    f.geometry.as_ref().map(|g| &g.value)
}

/// A GeoJSON `[lon, lat]` position.
fn position(c: &Position) -> Option<GeoPoint> {
    let (lon, lat) = (*c.as_slice().first()?, *c.as_slice().get(1)?);
    (lat.abs() <= 90.0 && lon.abs() <= 180.0).then_some(GeoPoint { lat, lon })
}

/// Where a run starts on a route and which way it goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunStart {
    /// Route chainage of the run's chainage 0.
    pub start_m: f64,
    /// The run goes towards decreasing route chainage.
    pub reverse: bool,
}

impl RunStart {
    /// Route chainage of a run chainage.
    pub fn route_m(&self, run_chainage_m: f64) -> f64 {
        if self.reverse {
            self.start_m - run_chainage_m
        } else {
            self.start_m + run_chainage_m
        }
    }
}

/// A run on a route: where it starts, or `None` to find that from the GNSS fixes
/// ([`crate::placement`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RunOnRoute {
    /// The route.
    pub route: Route,
    /// The run's start on it, when known.
    pub start: Option<RunStart>,
}

/// Fixes farther than this from the route are not on it (multipath, another line).
pub const MAX_OFF_ROUTE_M: f64 = 30.0;
impl Route {
    /// The route chainage of the point of the route nearest to `p`, and how far `p` is from
    /// it (metres, on the local tangent plane of each segment).
    pub fn project(&self, p: GeoPoint) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        for (w, c) in self.points.windows(2).zip(self.chainage_m.windows(2)) {
            let (mlat, mlon) = metres_per_degree(0.5 * (w[0].lat + w[1].lat));
            let (ex, ey) = ((w[1].lon - w[0].lon) * mlon, (w[1].lat - w[0].lat) * mlat);
            let (px, py) = ((p.lon - w[0].lon) * mlon, (p.lat - w[0].lat) * mlat);
            let len2 = ex * ex + ey * ey;
            let t = if len2 > 0.0 {
                ((px * ex + py * ey) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (px - t * ex).hypot(py - t * ey);
            if d < best.1 {
                best = (c[0] + t * (c[1] - c[0]), d);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metres(a: GeoPoint, b: GeoPoint) -> f64 {
        let (mlat, mlon) = metres_per_degree(a.lat);
        ((a.lat - b.lat) * mlat).hypot((a.lon - b.lon) * mlon)
    }

    /// A route file: east 952 m, then north 1109 m (and the directory that holds it).
    fn l_route_file() -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.geojson");
        std::fs::write(
            &p,
            r#"{"type":"LineString","coordinates":[[121.4,31.2],[121.41,31.2],[121.41,31.21]]}"#,
        )
        .unwrap();
        (dir, p)
    }

    const O: GeoPoint = GeoPoint {
        lat: 31.2,
        lon: 121.4,
    };

    #[test]
    fn a_route_reversed_places_every_chainage_at_its_mirror() {
        let (_dir, p) = l_route_file();
        let fwd = Route::from_geojson(&p).unwrap();
        // The first 1500 m (the corner at ~952 m inside), run back from 1500 m.
        let back = fwd.reversed(1500.0);
        assert!(
            (back.length_m() - 1500.0).abs() < 1e-6,
            "{}",
            back.length_m()
        );
        for c in [0.0, 100.0, 547.0, 548.5, 900.0, 1499.0, 1500.0] {
            let d = metres(back.position(c), fwd.position(1500.0 - c));
            assert!(d < 0.01, "{c} m: {d} m apart");
        }
    }

    #[test]
    fn straight_route_east_moves_longitude_only() {
        let r = Route::straight(O, 90.0, 1000.0);
        let p = r.position(1000.0);
        assert!((p.lat - 31.2).abs() < 1e-9);
        // 1 km at 31.2°N is about 0.01050° of longitude.
        assert!((p.lon - 121.4 - 0.010503).abs() < 2e-5, "{}", p.lon);
        let n = Route::straight(O, 0.0, 1000.0).position(1000.0);
        // 1 km north: about 0.009022°.
        assert!((n.lat - 31.2 - 0.009022).abs() < 2e-5, "{}", n.lat);
    }

    #[test]
    fn a_straight_route_written_and_read_back_places_chainage_alike() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.geojson");
        for heading in [0.0, 30.0, 135.0, 270.0] {
            let r = Route::straight(O, heading, 5000.0);
            std::fs::write(&p, r.to_geojson(0.0, 5000.0)).unwrap();
            let back = Route::from_geojson(&p).unwrap();
            assert!(
                (back.length_m() - 5000.0).abs() < 1e-6,
                "{}",
                back.length_m()
            );
            for c in [0.0, 1234.5, 5000.0] {
                let d = metres(back.position(c), r.position(c));
                assert!(d < 1e-4, "heading {heading}, {c} m: {d} m apart");
            }
        }
    }

    #[test]
    fn geojson_route_and_errors_name_file_and_fault() {
        let (_dir, p) = l_route_file();
        let r = Route::from_geojson(&p).unwrap();
        assert!(
            (r.length_m() - 952.0 - 1109.0).abs() < 10.0,
            "{}",
            r.length_m()
        );
        for (text, expect) in [
            ("<kml>not json</kml>", "not GeoJSON"),
            (r#"{"type":"Lane","coordinates":[1,2]}"#, "not GeoJSON"),
            (r#"{"type":"Point","coordinates":[1,2]}"#, "LineString"),
            (
                r#"{"type":"LineString","coordinates":[[121.4,31.2],[121.4,95]]}"#,
                "coordinates[1]",
            ),
            (
                r#"{"type":"LineString","coordinates":[[121.4,31.2]]}"#,
                "two positions",
            ),
            (
                r#"{"type":"LineString","coordinates":[[121.4,31.2],[121.4,31.2]]}"#,
                "length 0",
            ),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = Route::from_geojson(&p).unwrap_err().to_string();
            assert!(e.contains(expect) && e.contains("r.geojson"), "{e}");
        }
    }

    #[test]
    fn a_route_cut_out_keeps_its_geometry_from_the_new_origin() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.geojson");
        std::fs::write(
            &p,
            r#"{"type":"Feature","properties":{},"geometry":{"type":"LineString","coordinates":[[121.4,31.2],[121.41,31.2],[121.41,31.21]]}}"#,
        )
        .unwrap();
        let r = Route::from_geojson(&p).unwrap();
        std::fs::write(&p, r.to_geojson(500.0, 1500.0)).unwrap();
        let cut = Route::from_geojson(&p).unwrap();
        assert!((cut.length_m() - 1000.0).abs() < 0.01, "{}", cut.length_m());
        for c in [0.0, 300.0, 452.0, 700.0, 1000.0] {
            let d = metres(cut.position(c), r.position(500.0 + c));
            assert!(d < 0.01, "{c} m: {d} m apart");
        }
    }

    #[test]
    fn a_run_is_placed_from_its_start_either_way_and_past_the_ends() {
        let route = Route::straight(O, 90.0, 1000.0);
        let up = RunStart {
            start_m: 200.0,
            reverse: false,
        };
        let down = RunStart {
            reverse: true,
            ..up
        };
        assert!(metres(route.position(up.route_m(100.0)), route.position(300.0)) < 1e-6);
        assert!(metres(route.position(down.route_m(100.0)), route.position(100.0)) < 1e-6);
        // 50 m beyond the start of the route, on its line.
        let p = route.position(down.route_m(250.0));
        assert!((metres(p, O) - 50.0).abs() < 1e-3 && (p.lat - O.lat).abs() < 1e-9);
        assert!(p.lon < O.lon);
    }

    #[test]
    fn a_fix_projects_onto_the_nearest_segment() {
        let (_dir, p) = l_route_file();
        let r = Route::from_geojson(&p).unwrap();
        let (mlat, _) = metres_per_degree(31.2);
        for c in [100.0, 900.0, 1500.0, 2000.0] {
            let q = r.position(c);
            // 12 m to the left of the line (north on the first leg, west on the second).
            let off = if c < 952.0 {
                GeoPoint {
                    lat: q.lat + 12.0 / mlat,
                    lon: q.lon,
                }
            } else {
                GeoPoint {
                    lat: q.lat,
                    lon: q.lon - 12.0 / metres_per_degree(q.lat).1,
                }
            };
            let (at, d) = r.project(off);
            assert!(
                (at - c).abs() < 0.01 && (d - 12.0).abs() < 0.01,
                "{c}: {at} {d}"
            );
        }
    }

    #[test]
    fn a_map_lists_its_landmarks_and_names_a_bad_one() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("map.geojson");
        let r = Route::straight(O, 60.0, 3000.0);
        let listed = [
            Landmark {
                kind: LandmarkKind::Joint,
                route_chainage_m: 1250.0,
            },
            Landmark {
                kind: LandmarkKind::Weld,
                route_chainage_m: 400.25,
            },
            Landmark {
                kind: LandmarkKind::Weld,
                route_chainage_m: 2900.0,
            },
        ];
        // The part from 200 m to 2200 m: the weld at 2900 m is outside it.
        std::fs::write(&p, r.to_geojson_map(200.0, 2200.0, &listed)).unwrap();
        let back = Route::from_geojson(&p).unwrap();
        // The part is measured at its own mid-latitude: 1e-5 of its length off the whole's.
        assert!(
            (back.length_m() - 2000.0).abs() < 0.05,
            "{}",
            back.length_m()
        );
        let got: Vec<(LandmarkKind, f64)> = back
            .landmarks()
            .iter()
            .map(|l| (l.kind, l.route_chainage_m))
            .collect();
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0, LandmarkKind::Weld);
        assert!((got[0].1 - 200.25).abs() < 1e-9 && (got[1].1 - 1050.0).abs() < 1e-9);
        // Without route_chainage_m a point is placed where it projects onto the line.
        let q = r.position(700.0);
        let text = format!(
            r#"{{"type":"FeatureCollection","features":[
            {{"type":"Feature","properties":{{"kind":"platform_stop"}},"geometry":{{"type":"Point","coordinates":[{},{}]}}}},
            {{"type":"Feature","properties":{{}},"geometry":{}}}]}}"#,
            q.lon,
            q.lat,
            r.to_geojson(0.0, 3000.0)
        );
        std::fs::write(&p, text).unwrap();
        let back = Route::from_geojson(&p).unwrap();
        assert_eq!(back.landmarks()[0].kind, LandmarkKind::PlatformStop);
        assert!((back.landmarks()[0].route_chainage_m - 700.0).abs() < 0.01);
        for (props, expect) in [
            (r#"{"kind":"signal"}"#, "\"signal\""),
            (
                r#"{"kind":"weld","route_chainage_m":5000}"#,
                "route_chainage_m 5000",
            ),
        ] {
            let text = format!(
                r#"{{"type":"FeatureCollection","features":[
                {{"type":"Feature","properties":{{}},"geometry":{}}},
                {{"type":"Feature","properties":{props},"geometry":{{"type":"Point","coordinates":[121.4,31.2]}}}}]}}"#,
                r.to_geojson(0.0, 3000.0)
            );
            std::fs::write(&p, text).unwrap();
            let e = Route::from_geojson(&p).unwrap_err().to_string();
            assert!(
                e.contains("map.geojson") && e.contains("features[1]") && e.contains(expect),
                "{e}"
            );
        }
    }

    #[test]
    fn a_map_names_its_line_track_and_kilometres_and_a_bad_one() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("map.geojson");
        let r = Route::straight(O, 60.0, 3000.0).with_location(LineLocation {
            line: Some("M2".into()),
            track: Some("1".into()),
            km_at_start: Some(12.5),
        });
        // A part from 200 m: its first vertex is at km 12.7.
        std::fs::write(&p, r.to_geojson(200.0, 2200.0)).unwrap();
        let back = Route::from_geojson(&p).unwrap();
        let l = back.location();
        assert_eq!(
            (l.line.as_deref(), l.track.as_deref()),
            (Some("M2"), Some("1"))
        );
        assert!((l.km(1000.0).unwrap() - 13.7).abs() < 1e-9, "{l:?}");
        // The map with landmarks carries it too.
        std::fs::write(&p, r.to_geojson_map(0.0, 3000.0, &[])).unwrap();
        assert_eq!(Route::from_geojson(&p).unwrap().location(), r.location());
        // Without properties, nothing is guessed.
        let bare = Route::straight(O, 60.0, 3000.0);
        std::fs::write(&p, bare.to_geojson(0.0, 3000.0)).unwrap();
        let l = Route::from_geojson(&p).unwrap().location().clone();
        assert!(l.is_empty() && l.km(100.0).is_none(), "{l:?}");
        let line = bare.to_geojson(0.0, 3000.0);
        let with =
            |props: &str| format!(r#"{{"type":"Feature","properties":{props},"geometry":{line}}}"#);
        // A numbered track is the same track as its name.
        std::fs::write(&p, with(r#"{"track":2,"line":"M2"}"#)).unwrap();
        let l = Route::from_geojson(&p).unwrap().location().clone();
        assert_eq!(l.track.as_deref(), Some("2"));
        for (props, expect) in [
            (r#"{"km_at_start":"12+500"}"#, "km_at_start \"12+500\""),
            (r#"{"line":""}"#, "line \"\""),
            (r#"{"track":[1]}"#, "track [1]"),
        ] {
            std::fs::write(&p, with(props)).unwrap();
            let e = Route::from_geojson(&p).unwrap_err().to_string();
            assert!(e.contains("map.geojson") && e.contains(expect), "{e}");
        }
    }
}
