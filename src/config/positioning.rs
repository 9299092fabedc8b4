//! The positioning sections of the configuration: `[route]`, the track map the run is placed
//! on, and `[gnss]`, the receiver's error as the placement assumes it.

use super::SettingsError;
use crate::placement::GnssErrorModel;
use crate::route::{Route, RunOnRoute, RunStart};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[route]`: the track map. With one, every position (window, alarm) is the map's point at
/// the fused chainage; without, the GNSS fixes interpolated by distance (metres off: the
/// receiver's own error).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RouteSettings {
    /// GeoJSON LineString of the track (WGS-84, `[lon, lat]`), its length along it the route
    /// chainage; a relative path is relative to the configuration file; empty: no map.
    pub geojson: PathBuf,
    /// Route chainage of the run's start (the run's chainage 0); absent: found from the
    /// GNSS fixes projected onto the route (with the direction).
    pub start_m: Option<f64>,
    /// With `start_m`: the train runs towards decreasing route chainage.
    pub reverse: bool,
}

impl RouteSettings {
    /// A map named on a command line: `start` is the route chainage of the run's start in
    /// metres (the run going towards increasing chainage), or `gnss` to find start and
    /// direction from the fixes.
    pub fn from_args(geojson: &Path, start: &str) -> Result<RouteSettings, SettingsError> {
        let start_m = match start {
            "gnss" => None,
            s => Some(s.parse::<f64>().map_err(|_| SettingsError::Value {
                origin: "the command line".into(),
                key: "--route-start".into(),
                value: format!("{s:?}"),
                reason: "metres along the route, or gnss".into(),
            })?),
        };
        Ok(RouteSettings {
            geojson: geojson.to_path_buf(),
            start_m,
            ..RouteSettings::default()
        })
    }

    /// Reads and checks the map `geojson` names (none when empty): the map with the run's
    /// place on it. `origin` names the settings in errors.
    pub fn build(&self, origin: &str) -> Result<Option<RunOnRoute>, SettingsError> {
        if self.geojson.as_os_str().is_empty() {
            return Ok(None);
        }
        let bad = |key: &str, value: String, reason: String| SettingsError::Value {
            origin: origin.to_string(),
            key: key.to_string(),
            value,
            reason,
        };
        let route = Route::from_geojson(&self.geojson).map_err(|e| {
            bad(
                "route.geojson",
                format!("{:?}", self.geojson.display().to_string()),
                e.to_string(),
            )
        })?;
        if let Some(start_m) = self.start_m {
            if !(0.0..=route.length_m()).contains(&start_m) {
                return Err(bad(
                    "route.start_m",
                    start_m.to_string(),
                    format!("must lie on the route, 0 to {:.1} m", route.length_m()),
                ));
            }
        }
        Ok(Some(RunOnRoute {
            route,
            start: self.start_m.map(|start_m| RunStart {
                start_m,
                reverse: self.reverse,
            }),
        }))
    }
}

/// `[gnss]`: the receiver's error as the placement on the track map assumes it
/// ([`crate::placement`]), and the σ of positions given without a map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssSettings {
    /// 1σ of the receiver's slowly wandering error, per axis, m.
    pub sigma_m: f64,
    /// Its correlation time, s.
    pub correlation_s: f64,
}

impl Default for GnssSettings {
    fn default() -> Self {
        let m = GnssErrorModel::default();
        GnssSettings {
            sigma_m: m.sigma_m,
            correlation_s: m.correlation_s,
        }
    }
}

impl GnssSettings {
    /// The error model.
    pub fn model(&self) -> GnssErrorModel {
        GnssErrorModel {
            sigma_m: self.sigma_m,
            correlation_s: self.correlation_s,
            ..GnssErrorModel::default()
        }
    }
}
