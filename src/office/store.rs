//! The back office's database: every record the trains sent, by train and id. A record
//! received again (delivery is at least once) changes nothing; a track alarm's later revision
//! replaces the earlier one, an earlier one arriving late is ignored. Defects are not stored:
//! they are computed from these rows ([`super::merge`]), so they never disagree with them.
//!
//! Two databases, one schema: SQLite (WAL), embedded, `sqlite://PATH` (`sqlite:///var/lib/…`
//! absolute); PostgreSQL for a fleet, `postgres://USER[:PASSWORD]@HOST[:PORT]/DATABASE`.
//! The schema carries its version (SQLite's `PRAGMA user_version`, PostgreSQL's
//! `axlewatch_schema` table) and is migrated forward at open.

use super::merge::{Covered, Place, Sighting};
use crate::alarm::Record;
use crate::coverage::Inspection;
use crate::wheel::VehicleAlarm;
use rusqlite::{Connection, OptionalExtension};
use std::path::{Path, PathBuf};

/// Why the store failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// The database URL cannot be used.
    #[error("database {url:?}: {reason}")]
    Url {
        /// As given (without its password).
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// SQLite failed.
    #[error("back-office database {at}: {cause}")]
    Sqlite {
        /// The database.
        at: String,
        /// The cause.
        cause: rusqlite::Error,
    },
    /// PostgreSQL failed (or could not be reached).
    #[error("back-office database {at}: {}", with_causes(cause))]
    Postgres {
        /// The database (without its password).
        at: String,
        /// The cause.
        cause: postgres::Error,
    },
    /// Written by a newer axlewatch.
    #[error("back-office database {at} has schema version {found}; this axlewatch knows up to {}: use a newer one", SQLITE_MIGRATIONS.len())]
    Newer {
        /// The database.
        at: String,
        /// Its schema version.
        found: i64,
    },
    /// A stored record does not parse.
    #[error("back-office database {at}: the {table} row of train {train:?}, id {id:?}, is not a record: {cause}")]
    Record {
        /// The database.
        at: String,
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

/// `e` and what caused it ("error connecting to server: Connection refused").
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out = format!("{out}: {c}");
        cause = c.source();
    }
    out
}

/// The schema, one migration per version (how many are applied is the database's version).
/// Append only, to both lists alike: a database is migrated from its version on.
const SQLITE_MIGRATIONS: &[&str] = &[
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

/// The same schema in PostgreSQL's types (its REAL is single precision).
const POSTGRES_MIGRATIONS: &[&str] = &[
    // 1
    "CREATE TABLE track_alarms (
        train TEXT NOT NULL, id TEXT NOT NULL, revision BIGINT NOT NULL,
        time_s DOUBLE PRECISION NOT NULL, line TEXT, track TEXT, route_rail TEXT,
        route_chainage_m DOUBLE PRECISION,
        record TEXT NOT NULL, received_s DOUBLE PRECISION NOT NULL,
        PRIMARY KEY (train, id));
     CREATE INDEX track_alarms_place ON track_alarms (line, track, route_rail, route_chainage_m);
     CREATE TABLE vehicle_alarms (
        train TEXT NOT NULL, id TEXT NOT NULL, time_s DOUBLE PRECISION NOT NULL,
        axle BIGINT NOT NULL, rail TEXT NOT NULL, defect TEXT NOT NULL,
        record TEXT NOT NULL, received_s DOUBLE PRECISION NOT NULL,
        PRIMARY KEY (train, id));
     CREATE TABLE coverage (
        train TEXT NOT NULL, id TEXT NOT NULL, time_s DOUBLE PRECISION NOT NULL,
        line TEXT, track TEXT, route_rail TEXT,
        route_from_m DOUBLE PRECISION, route_to_m DOUBLE PRECISION,
        state TEXT NOT NULL, record TEXT NOT NULL, received_s DOUBLE PRECISION NOT NULL,
        PRIMARY KEY (train, id));
     CREATE INDEX coverage_place ON coverage (line, track, route_rail, route_from_m);
     CREATE TABLE rejected (
        received_s DOUBLE PRECISION NOT NULL, topic TEXT NOT NULL, reason TEXT NOT NULL,
        payload BYTEA NOT NULL);",
];

const _: () = assert!(SQLITE_MIGRATIONS.len() == POSTGRES_MIGRATIONS.len());

/// Taken while a PostgreSQL database is migrated, so two offices opening it at once do not
/// both migrate it ("axlewatch" in ASCII).
const MIGRATION_LOCK: i64 = 0x6178_6c65_7761_7463;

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

/// Where the records are kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Database {
    /// An SQLite file.
    Sqlite(PathBuf),
    /// A PostgreSQL server's database, by its URL.
    Postgres(String),
}

/// `url` without its password, for messages and logs.
fn without_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let Some(at) = rest.rfind('@') else {
        return url.to_string();
    };
    match rest[..at].split_once(':') {
        Some((user, _)) => format!("{scheme}://{user}:***{}", &rest[at..]),
        None => url.to_string(),
    }
}

impl Database {
    /// The database a URL names: `sqlite://PATH` (a plain path is one too; relative paths
    /// against `base`) or `postgres://…` / `postgresql://…`.
    pub fn parse(url: &str, base: &Path) -> Result<Database, StoreError> {
        let bad = |reason: String| StoreError::Url {
            url: without_password(url),
            reason,
        };
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            url.parse::<postgres::Config>()
                .map_err(|e| bad(format!("not a PostgreSQL URL: {e}")))?;
            return Ok(Database::Postgres(url.to_string()));
        }
        let path = if let Some(p) = url.strip_prefix("sqlite://") {
            p
        } else if url.contains("://") {
            return Err(bad(
                "expected sqlite://PATH (sqlite:///ABSOLUTE/PATH) or postgres://USER@HOST/DATABASE"
                    .into(),
            ));
        } else {
            url
        };
        if path.is_empty() {
            return Err(bad("no file named (sqlite://PATH)".into()));
        }
        let p = Path::new(path);
        Ok(Database::Sqlite(if p.is_relative() {
            base.join(p)
        } else {
            p.to_path_buf()
        }))
    }

    /// As a URL (`sqlite://` + the file's path).
    pub fn url(&self) -> String {
        match self {
            Database::Sqlite(p) => format!("sqlite://{}", p.display()),
            Database::Postgres(u) => u.clone(),
        }
    }

    /// For messages: the file, or the URL without its password.
    pub fn shown(&self) -> String {
        match self {
            Database::Sqlite(p) => p.display().to_string(),
            Database::Postgres(u) => without_password(u),
        }
    }
}

enum Conn {
    Sqlite(Connection),
    Postgres(Box<postgres::Client>),
}

/// A value bound to a statement of either database (each checks its column's type).
#[derive(Debug)]
enum V<'a> {
    Text(Option<&'a str>),
    Real(Option<f64>),
    Int(i64),
    Blob(&'a [u8]),
}

impl<'a> From<&'a str> for V<'a> {
    fn from(x: &'a str) -> Self {
        V::Text(Some(x))
    }
}
impl<'a> From<&'a String> for V<'a> {
    fn from(x: &'a String) -> Self {
        V::Text(Some(x))
    }
}
impl<'a> From<Option<&'a str>> for V<'a> {
    fn from(x: Option<&'a str>) -> Self {
        V::Text(x)
    }
}
impl From<f64> for V<'_> {
    fn from(x: f64) -> Self {
        V::Real(Some(x))
    }
}
impl From<Option<f64>> for V<'_> {
    fn from(x: Option<f64>) -> Self {
        V::Real(x)
    }
}
impl From<i64> for V<'_> {
    fn from(x: i64) -> Self {
        V::Int(x)
    }
}
impl<'a> From<&'a [u8]> for V<'a> {
    fn from(x: &'a [u8]) -> Self {
        V::Blob(x)
    }
}

impl rusqlite::ToSql for V<'_> {
    fn to_sql(&self, a: rusqlite::types::Assign) -> rusqlite::Result<()> {
        match self {
            V::Text(x) => x.to_sql(a),
            V::Real(x) => x.to_sql(a),
            V::Int(x) => x.to_sql(a),
            V::Blob(x) => x.to_sql(a),
        }
    }
}

impl postgres::types::ToSql for V<'_> {
    fn to_sql(
        &self,
        ty: &postgres::types::Type,
        out: &mut postgres::types::private::BytesMut,
    ) -> Result<postgres::types::IsNull, Box<dyn std::error::Error + Sync + Send>> {
        match self {
            V::Text(x) => x.to_sql(ty, out),
            V::Real(x) => x.to_sql(ty, out),
            V::Int(x) => x.to_sql(ty, out),
            V::Blob(x) => x.to_sql(ty, out),
        }
    }

    fn accepts(_: &postgres::types::Type) -> bool {
        // Checked per value, by the type it holds (`to_sql_checked`).
        true
    }

    fn to_sql_checked(
        &self,
        ty: &postgres::types::Type,
        out: &mut postgres::types::private::BytesMut,
    ) -> Result<postgres::types::IsNull, Box<dyn std::error::Error + Sync + Send>> {
        match self {
            V::Text(x) => x.to_sql_checked(ty, out),
            V::Real(x) => x.to_sql_checked(ty, out),
            V::Int(x) => x.to_sql_checked(ty, out),
            V::Blob(x) => x.to_sql_checked(ty, out),
        }
    }
}

/// The values of a statement's `$1`, `$2`, …
macro_rules! values {
    ($($x:expr),* $(,)?) => { [$(V::from($x)),*] };
}

/// The database, open.
pub struct Store {
    conn: Conn,
    at: String,
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or_default()
}

impl Store {
    /// Opens (creating and migrating) the database.
    pub fn open(db: &Database) -> Result<Store, StoreError> {
        let at = db.shown();
        let conn = match db {
            Database::Sqlite(path) => Conn::Sqlite(open_sqlite(path, &at)?),
            Database::Postgres(url) => Conn::Postgres(Box::new(open_postgres(url, &at)?)),
        };
        Ok(Store { conn, at })
    }

    /// Runs `sql` (written with PostgreSQL's `$N` parameters); how many rows it changed.
    fn execute(&mut self, sql: &str, values: &[V]) -> Result<u64, StoreError> {
        match &mut self.conn {
            Conn::Sqlite(c) => c
                .execute(&sql.replace('$', "?"), rusqlite::params_from_iter(values))
                .map(|n| n as u64)
                .map_err(sqlite_error(&self.at)),
            Conn::Postgres(c) => c
                .execute(sql, &postgres_values(values))
                .map_err(postgres_error(&self.at)),
        }
    }

    /// The first column of the first row `sql` gives, if any.
    fn first_int(&mut self, sql: &str, values: &[V]) -> Result<Option<i64>, StoreError> {
        match &mut self.conn {
            Conn::Sqlite(c) => c
                .query_row(
                    &sql.replace('$', "?"),
                    rusqlite::params_from_iter(values),
                    |r| r.get(0),
                )
                .optional()
                .map_err(sqlite_error(&self.at)),
            Conn::Postgres(c) => c
                .query_opt(sql, &postgres_values(values))
                .and_then(|r| r.map(|r| r.try_get(0)).transpose())
                .map_err(postgres_error(&self.at)),
        }
    }

    /// The rows of a query of three text columns.
    fn texts(&mut self, sql: &str) -> Result<Vec<[String; 3]>, StoreError> {
        match &mut self.conn {
            Conn::Sqlite(c) => {
                let err = sqlite_error(&self.at);
                let mut q = c.prepare(sql).map_err(err)?;
                let rows = q
                    .query_map([], |r| Ok([r.get(0)?, r.get(1)?, r.get(2)?]))
                    .map_err(err)?;
                rows.collect::<Result<_, _>>().map_err(err)
            }
            Conn::Postgres(c) => c
                .query(sql, &[])
                .and_then(|rows| {
                    rows.iter()
                        .map(|r| Ok([r.try_get(0)?, r.try_get(1)?, r.try_get(2)?]))
                        .collect()
                })
                .map_err(postgres_error(&self.at)),
        }
    }

    /// Stores `record` from `train` (committed when this returns).
    pub fn put(&mut self, train: &str, record: &Record) -> Result<Stored, StoreError> {
        let json = serde_json::to_string(record).expect("records serialise");
        let t = now_s();
        let rail = |r: Option<crate::protocol::Rail>| r.map(|r| r.name());
        let changed = match record {
            Record::Track(a) => {
                let before = self.first_int(
                    "SELECT revision FROM track_alarms WHERE train = $1 AND id = $2",
                    &values![train, &a.id],
                )?;
                let n = self.execute(
                    "INSERT INTO track_alarms (train, id, revision, time_s, line, track,
                        route_rail, route_chainage_m, record, received_s)
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)
                     ON CONFLICT (train, id) DO UPDATE SET revision = excluded.revision,
                        line = excluded.line, track = excluded.track,
                        route_rail = excluded.route_rail,
                        route_chainage_m = excluded.route_chainage_m,
                        record = excluded.record, received_s = excluded.received_s
                     WHERE excluded.revision > track_alarms.revision",
                    &values![
                        train,
                        &a.id,
                        i64::from(a.revision),
                        a.time_s,
                        a.line.as_deref(),
                        a.track.as_deref(),
                        rail(a.route_rail),
                        a.route_chainage_m,
                        &json,
                        t
                    ],
                )?;
                return Ok(match (n, before) {
                    (0, _) => Stored::Duplicate,
                    (_, None) => Stored::New,
                    (_, Some(_)) => Stored::Revised,
                });
            }
            Record::Vehicle(v) => self.execute(
                "INSERT INTO vehicle_alarms (train, id, time_s, axle, rail, defect, record, received_s)
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8) ON CONFLICT (train, id) DO NOTHING",
                &values![
                    train,
                    &v.id,
                    v.time_s,
                    i64::from(v.axle),
                    v.rail.name(),
                    v.defect.name(),
                    &json,
                    t
                ],
            )?,
            Record::Coverage(s) => {
                let (lo, hi) = match (s.route_from_m, s.route_to_m) {
                    (Some(a), Some(b)) => (Some(a.min(b)), Some(a.max(b))),
                    _ => (None, None),
                };
                self.execute(
                    "INSERT INTO coverage (train, id, time_s, line, track, route_rail,
                        route_from_m, route_to_m, state, record, received_s)
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11)
                     ON CONFLICT (train, id) DO NOTHING",
                    &values![
                        train,
                        &s.id,
                        s.time_s,
                        s.line.as_deref(),
                        s.track.as_deref(),
                        rail(s.route_rail),
                        lo,
                        hi,
                        s.state.name(),
                        &json,
                        t
                    ],
                )?
            }
        };
        Ok(if changed == 0 {
            Stored::Duplicate
        } else {
            Stored::New
        })
    }

    /// Keeps a message that is not a record, with why, for someone to look at.
    pub fn reject(&mut self, topic: &str, reason: &str, payload: &[u8]) -> Result<(), StoreError> {
        self.execute(
            "INSERT INTO rejected (received_s, topic, reason, payload) VALUES ($1, $2, $3, $4)",
            &values![now_s(), topic, reason, payload],
        )?;
        Ok(())
    }

    /// How many of each.
    pub fn counts(&mut self) -> Result<Counts, StoreError> {
        let mut n = |table: &str| -> Result<u64, StoreError> {
            Ok(self
                .first_int(&format!("SELECT count(*) FROM {table}"), &[])?
                .unwrap_or_default() as u64)
        };
        Ok(Counts {
            track_alarms: n("track_alarms")?,
            vehicle_alarms: n("vehicle_alarms")?,
            coverage: n("coverage")?,
            rejected: n("rejected")?,
        })
    }

    fn records(&mut self, table: &'static str) -> Result<Vec<(String, Record)>, StoreError> {
        let rows = self.texts(&format!(
            "SELECT train, id, record FROM {table} ORDER BY time_s, train, id"
        ))?;
        rows.into_iter()
            .map(|[train, id, json]| {
                let record = serde_json::from_str(&json).map_err(|cause| StoreError::Record {
                    at: self.at.clone(),
                    table,
                    train: train.clone(),
                    id,
                    cause,
                })?;
                Ok((train, record))
            })
            .collect()
    }
    /// The track alarms and coverage, placed on the map, for a merge.
    pub fn placed(&mut self) -> Result<Placed, StoreError> {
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
    pub fn vehicle_alarms(&mut self) -> Result<Vec<(String, VehicleAlarm)>, StoreError> {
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

/// An SQLite failure of the database `at`.
fn sqlite_error(at: &str) -> impl Fn(rusqlite::Error) -> StoreError + Copy + '_ {
    move |cause| StoreError::Sqlite {
        at: at.to_string(),
        cause,
    }
}

/// A PostgreSQL failure of the database `at`.
fn postgres_error(at: &str) -> impl Fn(postgres::Error) -> StoreError + Copy + '_ {
    move |cause| StoreError::Postgres {
        at: at.to_string(),
        cause,
    }
}

/// `values` as the PostgreSQL client takes them.
fn postgres_values<'a>(values: &'a [V]) -> Vec<&'a (dyn postgres::types::ToSql + Sync)> {
    values
        .iter()
        .map(|v| v as &(dyn postgres::types::ToSql + Sync))
        .collect()
}

fn open_sqlite(path: &Path, at: &str) -> Result<Connection, StoreError> {
    let err = sqlite_error(at);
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
    if found > SQLITE_MIGRATIONS.len() as i64 {
        return Err(StoreError::Newer {
            at: at.to_string(),
            found,
        });
    }
    for (i, m) in SQLITE_MIGRATIONS
        .iter()
        .enumerate()
        .skip(found.max(0) as usize)
    {
        let tx = conn.transaction().map_err(err)?;
        tx.execute_batch(m).map_err(err)?;
        tx.pragma_update(None, "user_version", i as i64 + 1)
            .map_err(err)?;
        tx.commit().map_err(err)?;
    }
    Ok(conn)
}

fn open_postgres(url: &str, at: &str) -> Result<postgres::Client, StoreError> {
    let err = postgres_error(at);
    let mut client = postgres::Client::connect(url, postgres::NoTls).map_err(err)?;
    let mut tx = client.transaction().map_err(err)?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
        .map_err(err)?;
    tx.batch_execute("CREATE TABLE IF NOT EXISTS axlewatch_schema (version BIGINT NOT NULL)")
        .map_err(err)?;
    let found: i64 = tx
        .query_opt("SELECT max(version) FROM axlewatch_schema", &[])
        .map_err(err)?
        .and_then(|r| r.get::<_, Option<i64>>(0))
        .unwrap_or(0);
    let known = POSTGRES_MIGRATIONS.len() as i64;
    if found > known {
        return Err(StoreError::Newer {
            at: at.to_string(),
            found,
        });
    }
    if found < known {
        for m in &POSTGRES_MIGRATIONS[found.max(0) as usize..] {
            tx.batch_execute(m).map_err(err)?;
        }
        tx.execute("DELETE FROM axlewatch_schema", &[])
            .map_err(err)?;
        tx.execute(
            "INSERT INTO axlewatch_schema (version) VALUES ($1)",
            &[&known],
        )
        .map_err(err)?;
    }
    tx.commit().map_err(err)?;
    Ok(client)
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
        let mut s = Store::open(&Database::Sqlite(dir.path().join("office.db"))).unwrap();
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
        let db = Database::Sqlite(path.clone());
        Store::open(&db)
            .unwrap()
            .put("t1", &alarm("r:L:1", 0, 1.0))
            .unwrap();
        // Opening again migrates nothing and keeps the rows.
        assert_eq!(Store::open(&db).unwrap().counts().unwrap().track_alarms, 1);
        Connection::open(&path)
            .unwrap()
            .pragma_update(None, "user_version", 99)
            .unwrap();
        let e = Store::open(&db).err().expect("refused").to_string();
        assert!(e.contains("office.db") && e.contains("version 99"), "{e}");
    }

    #[test]
    fn database_urls_name_an_sqlite_file_or_a_postgresql_database_or_are_refused_saying_why() {
        let base = Path::new("/etc/axlewatch");
        let sqlite = |url| match Database::parse(url, base).unwrap() {
            Database::Sqlite(p) => p,
            other => panic!("{url}: {other:?}"),
        };
        assert_eq!(
            sqlite("sqlite:///var/lib/axlewatch/office.db"),
            PathBuf::from("/var/lib/axlewatch/office.db")
        );
        assert_eq!(
            sqlite("sqlite://office.db"),
            PathBuf::from("/etc/axlewatch/office.db")
        );
        assert_eq!(sqlite("o.db"), PathBuf::from("/etc/axlewatch/o.db"));
        let pg = Database::parse("postgres://office:s3cret@db.example:5433/fleet", base).unwrap();
        assert_eq!(
            pg,
            Database::Postgres("postgres://office:s3cret@db.example:5433/fleet".into())
        );
        assert_eq!(pg.shown(), "postgres://office:***@db.example:5433/fleet");
        for (url, why) in [
            ("mysql://h/db", "expected sqlite://PATH"),
            ("sqlite://", "no file"),
            ("postgres://u@h:port/db", "not a PostgreSQL URL"),
        ] {
            let e = Database::parse(url, base).unwrap_err().to_string();
            assert!(e.contains(url) && e.contains(why), "{e}");
        }
        // A password is never shown, not even in a refusal.
        let e = Database::parse("postgres://u:s3cret@h:port/db", base)
            .unwrap_err()
            .to_string();
        assert!(!e.contains("s3cret") && e.contains("u:***@h:port"), "{e}");
    }
}
