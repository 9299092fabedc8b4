//! Chainage to WGS-84 position along the scenario's route (the daemon's [`Route`]).

use crate::scenario::TrackSpec;
pub use axlewatch_position::route::{metres_per_degree, GeoPoint, Route, RouteError};

/// Why a scenario's route could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrackRouteError {
    /// The GeoJSON file is unusable.
    #[error(transparent)]
    Route(#[from] RouteError),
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

/// The route a run follows: its track's ([`route_of_track`]), turned round for a run in
/// the decreasing direction (run chainage c is track chainage `length_m − c`).
pub fn route_of_run(s: &crate::scenario::Scenario) -> Result<Route, TrackRouteError> {
    let route = route_of_track(&s.track)?;
    Ok(match s.direction {
        crate::scenario::Direction::Increasing => route,
        crate::scenario::Direction::Decreasing => route.reversed(s.track.length_m),
    })
}

/// The route of a track spec: its GeoJSON path, or a straight line from the origin.
pub fn route_of_track(track: &TrackSpec) -> Result<Route, TrackRouteError> {
    let mut route = match &track.path {
        None => Route::straight(track.origin, track.heading_deg, track.length_m),
        Some(path) => Route::from_geojson(path.as_ref())?,
    };
    if let Some(location) = &track.location {
        route = route.with_location(location.clone());
    }
    if route.length_m() + 1e-6 < track.length_m {
        return Err(TrackRouteError::TooShort {
            path: track.path.clone().unwrap_or_default(),
            route_m: route.length_m(),
            track_m: track.length_m,
        });
    }
    Ok(route)
}
