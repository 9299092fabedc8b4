//! Chainage to WGS-84 position along the route.

use crate::scenario::{GeoPoint, TrackSpec};

/// WGS-84 semi-major axis.
const A_M: f64 = 6_378_137.0;
/// WGS-84 first eccentricity squared.
const E2: f64 = 6.694_379_990_14e-3;

/// Why a route could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RouteError {
    /// The GeoJSON file could not be read.
    #[error("cannot read route {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a GeoJSON LineString with at least two positions.
    #[error("route {path}: {reason}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The route is shorter than the track.
    #[error("route {path} is {route_m:.1} m long, shorter than track.length_m = {track_m}")]
    TooShort {
        /// The file.
        path: String,
        /// Its length.
        route_m: f64,
        /// The track length asked for.
        track_m: f64,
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

/// A route: a polyline with cumulative chainage.
#[derive(Debug, Clone)]
pub struct Route {
    points: Vec<GeoPoint>,
    chainage_m: Vec<f64>,
}

impl Route {
    /// The route of a track spec: its GeoJSON path, or a straight line from the origin.
    pub fn from_track(track: &TrackSpec) -> Result<Route, RouteError> {
        let route = match &track.path {
            None => Self::straight(track.origin, track.heading_deg, track.length_m),
            Some(path) => Self::from_geojson(path)?,
        };
        let len = *route.chainage_m.last().unwrap_or(&0.0);
        if len + 1e-6 < track.length_m {
            return Err(RouteError::TooShort {
                path: track.path.clone().unwrap_or_default(),
                route_m: len,
                track_m: track.length_m,
            });
        }
        Ok(route)
    }

    /// A straight route of `length_m` from `origin` on a heading (degrees from north).
    pub fn straight(origin: GeoPoint, heading_deg: f64, length_m: f64) -> Route {
        let (mlat, mlon) = metres_per_degree(origin.lat);
        let h = heading_deg.to_radians();
        let end = GeoPoint {
            lat: origin.lat + length_m * h.cos() / mlat,
            lon: origin.lon + length_m * h.sin() / mlon,
        };
        Route {
            points: vec![origin, end],
            chainage_m: vec![0.0, length_m],
        }
    }

    fn from_geojson(path: &str) -> Result<Route, RouteError> {
        let text = std::fs::read_to_string(path).map_err(|source| RouteError::Io {
            path: path.to_string(),
            source,
        })?;
        let fmt = |reason: &str| RouteError::Format {
            path: path.to_string(),
            reason: reason.to_string(),
        };
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| fmt(&e.to_string()))?;
        let geom = match v.get("type").and_then(|t| t.as_str()) {
            Some("Feature") => v.get("geometry").cloned().unwrap_or_default(),
            Some("FeatureCollection") => v
                .pointer("/features/0/geometry")
                .cloned()
                .unwrap_or_default(),
            _ => v,
        };
        if geom.get("type").and_then(|t| t.as_str()) != Some("LineString") {
            return Err(fmt("expected a LineString geometry"));
        }
        let coords = geom
            .get("coordinates")
            .and_then(|c| c.as_array())
            .ok_or_else(|| fmt("LineString has no coordinates"))?;
        let mut points = Vec::new();
        for (i, c) in coords.iter().enumerate() {
            let lon = c.get(0).and_then(|x| x.as_f64());
            let lat = c.get(1).and_then(|x| x.as_f64());
            match (lon, lat) {
                (Some(lon), Some(lat)) if lat.abs() <= 90.0 && lon.abs() <= 180.0 => {
                    points.push(GeoPoint { lat, lon })
                }
                _ => {
                    return Err(fmt(&format!(
                        "coordinates[{i}] is not a [lon, lat] position"
                    )))
                }
            }
        }
        if points.len() < 2 {
            return Err(fmt("a LineString needs at least two positions"));
        }
        let mut chainage_m = vec![0.0];
        for w in points.windows(2) {
            let (mlat, mlon) = metres_per_degree(0.5 * (w[0].lat + w[1].lat));
            let d = ((w[1].lat - w[0].lat) * mlat).hypot((w[1].lon - w[0].lon) * mlon);
            chainage_m.push(chainage_m.last().unwrap() + d);
        }
        Ok(Route { points, chainage_m })
    }

    /// Position at a chainage (clamped to the route).
    pub fn position(&self, chainage_m: f64) -> GeoPoint {
        let n = self.points.len();
        let k = self
            .chainage_m
            .partition_point(|&c| c <= chainage_m)
            .clamp(1, n - 1);
        let (c0, c1) = (self.chainage_m[k - 1], self.chainage_m[k]);
        let t = ((chainage_m - c0) / (c1 - c0).max(1e-9)).clamp(0.0, 1.0);
        let (a, b) = (self.points[k - 1], self.points[k]);
        GeoPoint {
            lat: a.lat + t * (b.lat - a.lat),
            lon: a.lon + t * (b.lon - a.lon),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_route_east_moves_longitude_only() {
        let o = GeoPoint {
            lat: 31.2,
            lon: 121.4,
        };
        let r = Route::straight(o, 90.0, 1000.0);
        let p = r.position(1000.0);
        assert!((p.lat - 31.2).abs() < 1e-9);
        // 1 km at 31.2°N is about 0.01050° of longitude.
        assert!((p.lon - 121.4 - 0.010503).abs() < 2e-5, "{}", p.lon);
        let n = Route::straight(o, 0.0, 1000.0).position(1000.0);
        // 1 km north: about 0.009022°.
        assert!((n.lat - 31.2 - 0.009022).abs() < 2e-5, "{}", n.lat);
    }

    #[test]
    fn geojson_route_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.geojson");
        std::fs::write(
            &p,
            r#"{"type":"LineString","coordinates":[[121.4,31.2],[121.41,31.2],[121.41,31.21]]}"#,
        )
        .unwrap();
        let r = Route::from_geojson(p.to_str().unwrap()).unwrap();
        let total = *r.chainage_m.last().unwrap();
        assert!((total - 952.0 - 1109.0).abs() < 10.0, "{total}");
        std::fs::write(&p, r#"{"type":"Point","coordinates":[1,2]}"#).unwrap();
        let e = Route::from_geojson(p.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("LineString"), "{e}");
    }
}
