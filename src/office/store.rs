//! The back office's database: every record the trains sent, by train and id. A record
//! received again (delivery is at least once) changes nothing; a track alarm's later revision
//! replaces the earlier one, an earlier one arriving late is ignored. Defects are not stored:
//! they are computed from these rows ([`super::merge`]), so they never disagree with them.
//!
//! SQLite (WAL) is the embedded database: `sqlite://PATH` (`sqlite:///var/lib/…` absolute).
//! The schema carries its version (`PRAGMA user_version`) and is migrated forward at open.

use super::merge::{Covered, Place, Sighting};
use crate::alarm::Record;
use crate::coverage::Inspection;
use crate::wheel::VehicleAlarm;
use rusqlite::{params, Connection};
use std::path::{Path, PathBuf};

/// Why the store failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// The database URL cannot be used.
    #[error("database {url:?}: {reason}")]
    Url {
        /// As given.
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// SQLite failed.
    #[error("back-office database {path}: {cause}")]
    Sqlite {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: rusqlite::Error,
    },
    /// Written by a newer axlewatch.
    #[error("back-office database {path} has schema version {found}; this axlewatch knows up to {}: use a newer one", MIGRATIONS.len())]
    Newer {
        /// The file.
        path: PathBuf,
        /// Its `PRAGMA user_version`.
        found: i64,
    },
    /// A stored record does not parse.
    #[error("back-office database {path}: the {table} row of train {train:?}, id {id:?}, is not a record: {cause}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Its table.
        table: &'static str,
        /// Its train.
        train: String,
        /// Its id.
        id: String,
        /// The cause.
        cause: serde_json::Error,
    },
}

/// The schema, one migration per version (`PRAGMA user_version` = how many are applied).
/// Append only: a database is migrated from its version on.
const MIGRATIONS: &[&str] = &[
    // 1: the records, by train and id, with the columns a merge selects on.
    "CREATE TABLE track_alarms (
        train TEXT NOT NULL, id TEXT NOT NULL, revision INTEGER NOT NULL,
        time_s REAL NOT NULL, line TEXT, track TEXT, route_rail TEXT, route_chainage_m REAL,
        record TEXT NOT NULL, received_s REAL NOT NULL,
        PRIMARY KEY (train, id));
     CREATE INDEX track_alarms_place ON track_alarms (line, track, route_rail, route_chainage_m);
     CREATE TABLE vehicle_alarms (
        train TEXT NOT NULL, id TEXT NOT NULL, time_s REAL NOT NULL,
        axle INTEGER NOT NULL, rail TEXT NOT NULL, defect TEXT NOT NULL,
        record TEXT NOT NULL, received_s REAL NOT NULL,
        PRIMARY KEY (train, id));
     CREATE TABLE coverage (
        train TEXT NOT NULL, id TEXT NOT NULL, time_s REAL NOT NULL,
        line TEXT, track TEXT, route_rail TEXT, route_from_m REAL, route_to_m REAL,
        state TEXT NOT NULL, record TEXT NOT NULL, received_s REAL NOT NULL,
        PRIMARY KEY (train, id));
     CREATE INDEX coverage_place ON coverage (line, track, route_rail, route_from_m);
     CREATE TABLE rejected (
        received_s REAL NOT NULL, topic TEXT NOT NULL, reason TEXT NOT NULL, payload BLOB NOT NULL);",
];

/// What storing a record did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stored {
    /// A record not seen before.
    New,
    /// A later revision of a track alarm.
    Revised,
    /// Already there (or an older revision): nothing changed.
    Duplicate,
}

/// What the database holds, for a summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    /// Track alarms (each at its latest revision).
    pub track_alarms: u64,
    /// Vehicle alarms.
    pub vehicle_alarms: u64,
    /// Coverage stretches.
    pub coverage: u64,
    /// Messages refused (not a record, or on a topic that is not ours).
    pub rejected: u64,
}

/// What a merge reads: the sightings and coverage placed on a map, and how many records
/// could not be (runs without a track map).
#[derive(Debug, Default)]
pub struct Placed {
    /// Track alarms with a route chainage.
    pub sightings: Vec<Sighting>,
    /// Coverage stretches with route ends.
    pub coverage: Vec<Covered>,
    /// Track alarms without one.
    pub unplaced_alarms: u64,
}

/// The database, open.
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

/// The SQLite file a `sqlite://PATH` URL names (a plain path is one too), relative paths
/// against `base`.
pub fn sqlite_path(url: &str, base: &Path) -> Result<PathBuf, StoreError> {
    let bad = |reason: &str| StoreError::Url {
        url: url.to_string(),
        reason: reason.to_string(),
    };
    let path = if let Some(p) = url.strip_prefix("sqlite://") {
        p
    } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        return Err(bad(
            "PostgreSQL is not supported by this axlewatch yet: use sqlite://PATH",
        ));
    } else if url.contains("://") {
        return Err(bad("expected sqlite://PATH (sqlite:///ABSOLUTE/PATH)"));
    } else {
        url
    };
    if path.is_empty() {
        return Err(bad("no file named (sqlite://PATH)"));
    }
    let p = Path::new(path);
    Ok(if p.is_relative() {
        base.join(p)
    } else {
        p.to_path_buf()
    })
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or_default()
}

impl Store {
    /// Opens (creating and migrating) the database at `path`.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        let err = |cause| StoreError::Sqlite {
            path: path.to_path_buf(),
            cause,
        };
        let mut conn = Connection::open(path).map_err(err)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(err)?;
        // A record is acknowledged to the broker once committed: it must survive a crash.
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(err)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(err)?;
        let found: i64 = conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(err)?;
        if found > MIGRATIONS.len() as i64 {
            return Err(StoreError::Newer {
                path: path.to_path_buf(),
                found,
            });
        }
        for (i, m) in MIGRATIONS.iter().enumerate().skip(found.max(0) as usize) {
            let tx = conn.transaction().map_err(err)?;
            tx.execute_batch(m).map_err(err)?;
            tx.pragma_update(None, "user_version", i as i64 + 1)
                .map_err(err)?;
            tx.commit().map_err(err)?;
        }
        Ok(Store {
            conn,
            path: path.to_path_buf(),
        })
    }

    fn err(&self, cause: rusqlite::Error) -> StoreError {
        StoreError::Sqlite {
            path: self.path.clone(),
            cause,
        }
    }

    /// Stores `record` from `train` (committed when this returns).
    pub fn put(&mut self, train: &str, record: &Record) -> Result<Stored, StoreError> {
        let json = serde_json::to_string(record).expect("records serialise");
        let t = now_s();
        let rail = |r: Option<crate::protocol::Rail>| r.map(|r| r.name());
        let changed = match record {
            Record::Track(a) => {
                let before: Option<i64> = self
                    .conn
                    .query_row(
                        "SELECT revision FROM track_alarms WHERE train = ?1 AND id = ?2",
                        params![train, a.id],
                        |r| r.get(0),
                    )
                    .map(Some)
                    .or_else(|e| match e {
                        rusqlite::Error::QueryReturnedNoRows => Ok(None),
                        e => Err(e),
                    })
                    .map_err(|e| self.err(e))?;
                let n = self
                    .conn
                    .execute(
                        "INSERT INTO track_alarms (train, id, revision, time_s, line, track,
                            route_rail, route_chainage_m, record, received_s)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)
                         ON CONFLICT (train, id) DO UPDATE SET revision = excluded.revision,
                            line = excluded.line, track = excluded.track,
                            route_rail = excluded.route_rail,
                            route_chainage_m = excluded.route_chainage_m,
                            record = excluded.record, received_s = excluded.received_s
                         WHERE excluded.revision > track_alarms.revision",
                        params![
                            train,
                            a.id,
                            a.revision,
                            a.time_s,
                            a.line,
                            a.track,
                            rail(a.route_rail),
                            a.route_chainage_m,
                            json,
                            t
                        ],
                    )
                    .map_err(|e| self.err(e))?;
                return Ok(match (n, before) {
                    (0, _) => Stored::Duplicate,
                    (_, None) => Stored::New,
                    (_, Some(_)) => Stored::Revised,
                });
            }
            Record::Vehicle(v) => self.conn.execute(
                "INSERT INTO vehicle_alarms (train, id, time_s, axle, rail, defect, record, received_s)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8) ON CONFLICT (train, id) DO NOTHING",
                params![train, v.id, v.time_s, v.axle, v.rail.name(), v.defect.name(), json, t],
            ),
            Record::Coverage(s) => {
                let (lo, hi) = match (s.route_from_m, s.route_to_m) {
                    (Some(a), Some(b)) => (Some(a.min(b)), Some(a.max(b))),
                    _ => (None, None),
                };
                self.conn.execute(
                    "INSERT INTO coverage (train, id, time_s, line, track, route_rail,
                        route_from_m, route_to_m, state, record, received_s)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)
                     ON CONFLICT (train, id) DO NOTHING",
                    params![
                        train,
                        s.id,
                        s.time_s,
                        s.line,
                        s.track,
                        rail(s.route_rail),
                        lo,
                        hi,
                        s.state.name(),
                        json,
                        t
                    ],
                )
            }
        }
        .map_err(|e| self.err(e))?;
        Ok(if changed == 0 {
            Stored::Duplicate
        } else {
            Stored::New
        })
    }

    /// Keeps a message that is not a record, with why, for someone to look at.
    pub fn reject(&mut self, topic: &str, reason: &str, payload: &[u8]) -> Result<(), StoreError> {
        self.conn
            .execute(
                "INSERT INTO rejected (received_s, topic, reason, payload) VALUES (?1, ?2, ?3, ?4)",
                params![now_s(), topic, reason, payload],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// How many of each.
    pub fn counts(&self) -> Result<Counts, StoreError> {
        let n = |table: &str| -> Result<u64, StoreError> {
            self.conn
                .query_row(&format!("SELECT count(*) FROM {table}"), [], |r| {
                    r.get::<_, i64>(0)
                })
                .map(|n| n as u64)
                .map_err(|e| self.err(e))
        };
        Ok(Counts {
            track_alarms: n("track_alarms")?,
            vehicle_alarms: n("vehicle_alarms")?,
            coverage: n("coverage")?,
            rejected: n("rejected")?,
        })
    }

    fn records(&self, table: &'static str) -> Result<Vec<(String, Record)>, StoreError> {
        let mut q = self
            .conn
            .prepare(&format!(
                "SELECT train, id, record FROM {table} ORDER BY time_s, train, id"
            ))
            .map_err(|e| self.err(e))?;
        let rows = q
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                ))
            })
            .map_err(|e| self.err(e))?;
        let mut out = Vec::new();
        for row in rows {
            let (train, id, json) = row.map_err(|e| self.err(e))?;
            let record = serde_json::from_str(&json).map_err(|cause| StoreError::Record {
                path: self.path.clone(),
                table,
                train: train.clone(),
                id,
                cause,
            })?;
            out.push((train, record));
        }
        Ok(out)
    }

    /// The track alarms and coverage, placed on the map, for a merge.
    pub fn placed(&self) -> Result<Placed, StoreError> {
        let mut out = Placed::default();
        for (train, r) in self.records("track_alarms")? {
            let Record::Track(a) = r else { continue };
            let (Some(route_m), Some(rail)) = (a.route_chainage_m, a.route_rail) else {
                out.unplaced_alarms += 1;
                continue;
            };
            out.sightings.push(Sighting {
                source: source_of(&a.id).to_string(),
                train,
                time_s: a.time_s,
                place: Place {
                    line: a.line.clone().unwrap_or_default(),
                    track: a.track.clone().unwrap_or_default(),
                    rail,
                },
                route_m,
                route_extent_m: a.route_from_m.zip(a.route_to_m),
                sigma_m: a.position_sigma_m,
                tss: a.tss,
                confidence: a.confidence,
                severity_db: a.severity_db,
                lat: a.lat,
                lon: a.lon,
                id: a.id,
            });
        }
        for (train, r) in self.records("coverage")? {
            let Record::Coverage(s) = r else { continue };
            let (Some(a), Some(b), Some(rail)) = (s.route_from_m, s.route_to_m, s.route_rail)
            else {
                continue;
            };
            out.coverage.push(Covered {
                source: source_of(&s.id).to_string(),
                train,
                time_s: s.time_s,
                place: Place {
                    line: s.line.clone().unwrap_or_default(),
                    track: s.track.clone().unwrap_or_default(),
                    rail,
                },
                route_m: (a.min(b), a.max(b)),
                inspected: s.state == Inspection::Inspected,
                id: s.id,
            });
        }
        Ok(out)
    }

    /// The vehicle alarms, by train then time.
    pub fn vehicle_alarms(&self) -> Result<Vec<(String, VehicleAlarm)>, StoreError> {
        let mut out: Vec<(String, VehicleAlarm)> = self
            .records("vehicle_alarms")?
            .into_iter()
            .filter_map(|(t, r)| match r {
                Record::Vehicle(v) => Some((t, v)),
                _ => None,
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.time_s.total_cmp(&b.1.time_s)));
        Ok(out)
    }
}

/// The run an id came from: its first field (`replay-…`, `run-…`).
fn source_of(id: &str) -> &str {
    id.split(':').next().unwrap_or(id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::alarm::Alarm;

    fn alarm(id: &str, revision: u32, route_m: f64) -> Record {
        let mut a = Alarm::for_test(id, route_m);
        a.revision = revision;
        a.route_chainage_m = Some(route_m);
        a.route_rail = Some(crate::protocol::Rail::Left);
        a.line = Some("L1".into());
        Record::Track(a)
    }

    #[test]
    fn a_record_twice_changes_nothing_and_only_a_later_revision_replaces_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(&dir.path().join("office.db")).unwrap();
        assert_eq!(s.put("t1", &alarm("r:L:1", 0, 100.0)).unwrap(), Stored::New);
        assert_eq!(
            s.put("t1", &alarm("r:L:1", 0, 100.0)).unwrap(),
            Stored::Duplicate
        );
        // Another train's alarm of the same id is its own.
        assert_eq!(s.put("t2", &alarm("r:L:1", 0, 100.0)).unwrap(), Stored::New);
        assert_eq!(
            s.put("t1", &alarm("r:L:1", 2, 101.0)).unwrap(),
            Stored::Revised
        );
        // Revision 1 arriving after 2 (sent again after a lost acknowledgement): ignored.
        assert_eq!(
            s.put("t1", &alarm("r:L:1", 1, 99.0)).unwrap(),
            Stored::Duplicate
        );
        let p = s.placed().unwrap();
        let t1: Vec<f64> = p
            .sightings
            .iter()
            .filter(|x| x.train == "t1")
            .map(|x| x.route_m)
            .collect();
        assert_eq!(t1, vec![101.0]);
        assert_eq!(p.sightings[0].source, "r");
        assert_eq!(s.counts().unwrap().track_alarms, 2);
    }

    #[test]
    fn a_database_is_migrated_once_and_one_from_a_newer_axlewatch_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("office.db");
        Store::open(&path)
            .unwrap()
            .put("t1", &alarm("r:L:1", 0, 1.0))
            .unwrap();
        // Opening again migrates nothing and keeps the rows.
        assert_eq!(
            Store::open(&path).unwrap().counts().unwrap().track_alarms,
            1
        );
        Connection::open(&path)
            .unwrap()
            .pragma_update(None, "user_version", 99)
            .unwrap();
        let e = Store::open(&path).err().expect("refused").to_string();
        assert!(e.contains("office.db") && e.contains("version 99"), "{e}");
    }

    #[test]
    fn database_urls_name_an_sqlite_file_or_are_refused_saying_why() {
        let base = Path::new("/etc/axlewatch");
        assert_eq!(
            sqlite_path("sqlite:///var/lib/axlewatch/office.db", base).unwrap(),
            PathBuf::from("/var/lib/axlewatch/office.db")
        );
        assert_eq!(
            sqlite_path("sqlite://office.db", base).unwrap(),
            PathBuf::from("/etc/axlewatch/office.db")
        );
        assert_eq!(
            sqlite_path("o.db", base).unwrap(),
            PathBuf::from("/etc/axlewatch/o.db")
        );
        for (url, why) in [
            ("postgres://u@h/db", "PostgreSQL"),
            ("mysql://h/db", "expected sqlite://PATH"),
            ("sqlite://", "no file"),
        ] {
            let e = sqlite_path(url, base).unwrap_err().to_string();
            assert!(e.contains(url) && e.contains(why), "{e}");
        }
    }
}
