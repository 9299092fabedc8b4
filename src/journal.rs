//! The alarm journal: every alarm is committed to SQLite (WAL, synchronous=FULL) before it is
//! published, so a published alarm survives any crash; ids are unique, so a replay after a
//! restart records nothing twice; alarms committed but not yet marked published are published
//! again at the next start (subscribers may see such an alarm twice, never zero times).
//! The crew's verdicts on alarms are rows of their own: an alarm is never overwritten by
//! what was found on site.

use crate::alarm::Alarm;
use crate::wheel::VehicleAlarm;
use rusqlite::{params, Connection, OptionalExtension};
use std::path::{Path, PathBuf};

/// Why the journal failed.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// SQLite failed.
    #[error("alarm journal {path}: {cause}")]
    Sqlite {
        /// The database.
        path: PathBuf,
        /// The cause (in the message, so not also a `source`).
        cause: rusqlite::Error,
    },
    /// An SQLite database, but not an alarm journal.
    #[error("{path} is not an alarm journal (no alarms table)")]
    NotAJournal {
        /// The database.
        path: PathBuf,
    },
    /// Written by a newer axlewatch, whose tables this one does not know.
    #[error("alarm journal {path} has schema version {found}; this axlewatch reads up to {SCHEMA_VERSION}: use the axlewatch that wrote it, or a newer one")]
    Newer {
        /// The database.
        path: PathBuf,
        /// Its `PRAGMA user_version`.
        found: i64,
    },
    /// No alarm of that id.
    #[error("alarm journal {path} has no alarm {id:?} (see `axlewatch alarms --db {path}`)")]
    NoSuchAlarm {
        /// The database.
        path: PathBuf,
        /// The id asked for.
        id: String,
    },
    /// A stored record does not parse.
    #[error("alarm journal {path}: row {seq} is not an alarm record: {cause}")]
    Record {
        /// The database.
        path: PathBuf,
        /// Its row.
        seq: i64,
        /// The cause.
        cause: serde_json::Error,
    },
}

/// The journal, open.
pub struct Journal {
    conn: Connection,
    path: PathBuf,
}

/// The crew's verdict on an alarm, after inspecting the site.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum FieldVerdict {
    /// The defect is there, as alarmed.
    Confirmed,
    /// Nothing (or nothing of that class) was found: a false alarm.
    False,
    /// The defect was there and has been repaired.
    Repaired,
}

impl FieldVerdict {
    /// As written in the journal and the exports.
    pub fn name(self) -> &'static str {
        match self {
            FieldVerdict::Confirmed => "confirmed",
            FieldVerdict::False => "false",
            FieldVerdict::Repaired => "repaired",
        }
    }

    fn parse(s: &str) -> Option<FieldVerdict> {
        [
            FieldVerdict::Confirmed,
            FieldVerdict::False,
            FieldVerdict::Repaired,
        ]
        .into_iter()
        .find(|v| v.name() == s)
    }

    /// Whether the alarm was right (a repaired defect was there).
    pub fn alarm_was_right(self) -> bool {
        self != FieldVerdict::False
    }
}

/// A verdict recorded against an alarm.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ack {
    /// The alarm (track or vehicle).
    pub alarm_id: String,
    /// What the crew found.
    pub verdict: FieldVerdict,
    /// Their words, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// When it was recorded, RFC 3339 UTC.
    pub time_utc: String,
    /// The same, Unix seconds.
    pub time_s: f64,
}

/// The journal's schema version (`PRAGMA user_version`): 1 the alarm tables, 2 with the
/// crew's verdicts and the runs' coverage, 3 with the alarms' evidence images, the runs'
/// counters and the records' fields as columns. An older
/// journal is brought up to it when opened for writing.
pub const SCHEMA_VERSION: i64 = 4;

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS alarms (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    time_s REAL NOT NULL,
    record TEXT NOT NULL,
    published INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS alarms_time ON alarms(time_s);
CREATE TABLE IF NOT EXISTS vehicle_alarms (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    time_s REAL NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS verdicts (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    alarm_id TEXT NOT NULL,
    verdict TEXT NOT NULL CHECK (verdict IN ('confirmed', 'false', 'repaired')),
    note TEXT,
    time_s REAL NOT NULL,
    time_utc TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS verdicts_alarm ON verdicts(alarm_id);
CREATE TABLE IF NOT EXISTS coverage (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    time_s REAL NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS evidence (
    alarm_id TEXT NOT NULL,
    channel INTEGER NOT NULL,
    start_m REAL NOT NULL,
    end_m REAL NOT NULL,
    tss INTEGER NOT NULL,
    confidence REAL NOT NULL,
    png BLOB NOT NULL,
    PRIMARY KEY (alarm_id, channel)
);
CREATE TABLE IF NOT EXISTS health (
    source TEXT NOT NULL,
    started_s REAL NOT NULL,
    time_s REAL NOT NULL,
    record TEXT NOT NULL,
    PRIMARY KEY (source, started_s)
);
";

/// The record fields each table also shows as columns of their own (SQLite generated columns,
/// read from `record`, so they never disagree with it): what a query by hand filters on.
const RECORD_COLUMNS: [(&str, &[(&str, &str)]); 3] = [
    (
        "alarms",
        &[
            ("revision", "INTEGER"),
            ("chainage_m", "REAL"),
            ("rail", "TEXT"),
            ("tss", "INTEGER"),
            ("class", "TEXT"),
            ("confidence", "REAL"),
            ("severity_db", "REAL"),
            ("lat", "REAL"),
            ("lon", "REAL"),
            ("position_sigma_m", "REAL"),
            ("route_chainage_m", "REAL"),
            ("route_rail", "TEXT"),
            ("line", "TEXT"),
            ("track", "TEXT"),
            ("km", "REAL"),
            ("from_m", "REAL"),
            ("to_m", "REAL"),
        ],
    ),
    (
        "vehicle_alarms",
        &[
            ("axle", "INTEGER"),
            ("rail", "TEXT"),
            ("defect", "TEXT"),
            ("chainage_m", "REAL"),
            ("confidence", "REAL"),
        ],
    ),
    (
        "coverage",
        &[
            ("rail", "TEXT"),
            ("state", "TEXT"),
            ("from_m", "REAL"),
            ("to_m", "REAL"),
            ("route_from_m", "REAL"),
            ("route_to_m", "REAL"),
            ("route_rail", "TEXT"),
        ],
    ),
];

/// What the uplink has had acknowledged (version 4): the revision of each track alarm, and
/// whether each vehicle alarm and coverage stretch was.
const UPLINK_COLUMNS: [(&str, &str); 3] = [
    ("alarms", "uplinked_revision INTEGER"),
    ("vehicle_alarms", "uplinked INTEGER NOT NULL DEFAULT 0"),
    ("coverage", "uplinked INTEGER NOT NULL DEFAULT 0"),
];

/// The records the uplink has still to send, oldest first: a track alarm whose revision the
/// broker has not acknowledged, vehicle alarms and coverage it has not.
const TO_UPLINK: &str = "
    SELECT 'track', seq, coalesce(revision, 0), time_s, record, 0 FROM alarms
        WHERE uplinked_revision IS NULL OR uplinked_revision < coalesce(revision, 0)
    UNION ALL SELECT 'vehicle', seq, 0, time_s, record, 1 FROM vehicle_alarms WHERE uplinked = 0
    UNION ALL SELECT 'coverage', seq, 0, time_s, record, 2 FROM coverage WHERE uplinked = 0";

/// A record the uplink sends: its table, row and revision.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UplinkKey {
    /// `track`, `vehicle` or `coverage`: the record's `target`.
    target: &'static str,
    seq: i64,
    revision: i64,
}

impl UplinkKey {
    /// The record's `target` (and the last level of its topic).
    pub fn target(&self) -> &'static str {
        self.target
    }
}

/// Adds the [`RECORD_COLUMNS`] a table lacks (all of them in a journal older than them), and
/// the [`UPLINK_COLUMNS`].
fn add_record_columns(conn: &Connection) -> rusqlite::Result<()> {
    for (table, column) in UPLINK_COLUMNS {
        let name = column.split(' ').next().expect("a name");
        let have: bool = conn.query_row(
            &format!("SELECT count(*) FROM pragma_table_xinfo('{table}') WHERE name = ?1"),
            params![name],
            |r| r.get::<_, i64>(0).map(|n| n > 0),
        )?;
        if !have {
            conn.execute_batch(&format!("ALTER TABLE {table} ADD COLUMN {column}"))?;
        }
    }
    for (table, columns) in RECORD_COLUMNS {
        // table_xinfo, unlike table_info, lists generated columns.
        let have: Vec<String> = conn
            .prepare(&format!("SELECT name FROM pragma_table_xinfo('{table}')"))?
            .query_map([], |r| r.get(0))?
            .collect::<Result<_, _>>()?;
        for (name, ty) in columns {
            if !have.iter().any(|h| h == name) {
                conn.execute_batch(&format!(
                    "ALTER TABLE {table} ADD COLUMN {name} {ty} \
                     GENERATED ALWAYS AS (json_extract(record, '$.{name}')) VIRTUAL"
                ))?;
            }
        }
    }
    Ok(())
}

/// A run's counters as the journal last recorded them.
#[derive(Debug, Clone, PartialEq)]
pub struct RunHealth {
    /// The run's source (what its alarm ids start with).
    pub source: String,
    /// When the run started, Unix seconds.
    pub started_s: f64,
    /// When the counters were recorded, Unix seconds.
    pub time_s: f64,
    /// The counters ([`crate::counters::Summary`]), by name.
    pub counters: serde_json::Map<String, serde_json::Value>,
}

/// One window that raised an alarm, as the journal keeps it.
#[derive(Debug, Clone, PartialEq)]
pub struct EvidenceRow {
    /// Accelerometer channel (axle = channel / 2 + 1).
    pub channel: u8,
    /// The window's chainage, from and to, m.
    pub start_m: f64,
    /// See `start_m`.
    pub end_m: f64,
    /// What the model called the window and how sure it was.
    pub tss: u8,
    /// See `tss`.
    pub confidence: f64,
    /// The image ([`crate::evidence::WindowEvidence::png`]).
    pub png: Vec<u8>,
}

impl From<&crate::evidence::WindowEvidence> for EvidenceRow {
    fn from(e: &crate::evidence::WindowEvidence) -> EvidenceRow {
        EvidenceRow {
            channel: e.channel,
            start_m: e.start_m,
            end_m: e.end_m,
            tss: e.tss,
            confidence: e.confidence as f64,
            png: e.png(),
        }
    }
}

/// The evidence rows of alarms held in memory (a run's alarms before any journal), by id.
pub fn evidence_of(alarms: &[Alarm]) -> std::collections::HashMap<String, Vec<EvidenceRow>> {
    alarms
        .iter()
        .filter(|a| !a.evidence.is_empty())
        .map(|a| {
            let rows = a.evidence.iter().map(|e| EvidenceRow::from(&**e)).collect();
            (a.id.clone(), rows)
        })
        .collect()
}

impl Journal {
    /// Opens (creating) the journal at `path`; its directory must exist.
    pub fn open(path: &Path) -> Result<Journal, JournalError> {
        let err = |cause| JournalError::Sqlite {
            path: path.to_path_buf(),
            cause,
        };
        let conn = Connection::open(path).map_err(err)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(err)?;
        // FULL: a committed alarm survives power loss, not only a crash of the process.
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(err)?;
        // The journal is appended to and looked up by id: a small page cache is enough, and
        // bounds the daemon's memory below SQLite's 2 MB default (the soak's RSS target).
        conn.pragma_update(None, "cache_size", -256).map_err(err)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(err)?;
        let found: i64 = conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(err)?;
        if found > SCHEMA_VERSION {
            return Err(JournalError::Newer {
                path: path.to_path_buf(),
                found,
            });
        }
        // Every change so far only added tables and columns: adding what is missing migrates.
        conn.execute_batch(SCHEMA).map_err(err)?;
        add_record_columns(&conn).map_err(err)?;
        conn.pragma_update(None, "user_version", SCHEMA_VERSION)
            .map_err(err)?;
        Ok(Journal {
            conn,
            path: path.to_path_buf(),
        })
    }

    /// Opens an existing journal read-only (for `axlewatch alarms`).
    pub fn open_existing(path: &Path) -> Result<Journal, JournalError> {
        let conn = Connection::open_with_flags(
            path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|cause| JournalError::Sqlite {
            path: path.to_path_buf(),
            cause,
        })?;
        let j = Journal {
            conn,
            path: path.to_path_buf(),
        };
        // SQLite reads the file lazily: this is where a non-database fails.
        if !j.has_table("alarms")? {
            return Err(JournalError::NotAJournal { path: j.path });
        }
        let found: i64 = j
            .conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(|c| j.err(c))?;
        if found > SCHEMA_VERSION {
            return Err(JournalError::Newer {
                path: j.path,
                found,
            });
        }
        Ok(j)
    }

    fn has_table(&self, name: &str) -> Result<bool, JournalError> {
        self.conn
            .query_row(
                "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = ?1",
                params![name],
                |r| r.get::<_, i64>(0),
            )
            .map(|n| n > 0)
            .map_err(|c| self.err(c))
    }

    /// Records the crew's verdict on alarm `alarm_id` (track or vehicle), which must be in
    /// the journal. A new row: the alarm and earlier verdicts stay as they were.
    pub fn acknowledge(&mut self, ack: &Ack) -> Result<(), JournalError> {
        let known: i64 = self
            .conn
            .query_row(
                "SELECT (SELECT count(*) FROM alarms WHERE id = ?1)
                      + (SELECT count(*) FROM vehicle_alarms WHERE id = ?1)",
                params![ack.alarm_id],
                |r| r.get(0),
            )
            .map_err(|e| self.err(e))?;
        if known == 0 {
            return Err(JournalError::NoSuchAlarm {
                path: self.path.clone(),
                id: ack.alarm_id.clone(),
            });
        }
        self.conn
            .execute(
                "INSERT INTO verdicts (alarm_id, verdict, note, time_s, time_utc)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![
                    ack.alarm_id,
                    ack.verdict.name(),
                    ack.note,
                    ack.time_s,
                    ack.time_utc
                ],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Every verdict, in the order recorded (none in a journal older than verdicts).
    pub fn verdicts(&self) -> Result<Vec<Ack>, JournalError> {
        if !self.has_table("verdicts")? {
            return Ok(Vec::new());
        }
        let mut stmt = self
            .conn
            .prepare("SELECT alarm_id, verdict, note, time_s, time_utc FROM verdicts ORDER BY seq")
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, Option<String>>(2)?,
                    r.get::<_, f64>(3)?,
                    r.get::<_, String>(4)?,
                ))
            })
            .map_err(|e| self.err(e))?;
        let mut out = Vec::new();
        for row in rows {
            let (alarm_id, verdict, note, time_s, time_utc) = row.map_err(|e| self.err(e))?;
            // The table's CHECK admits only known verdicts.
            let verdict = FieldVerdict::parse(&verdict).expect("checked by the schema");
            out.push(Ack {
                alarm_id,
                verdict,
                note,
                time_utc,
                time_s,
            });
        }
        Ok(out)
    }

    /// The latest verdict on each alarm that has one.
    pub fn latest_verdicts(&self) -> Result<std::collections::HashMap<String, Ack>, JournalError> {
        Ok(self
            .verdicts()?
            .into_iter()
            .map(|a| (a.alarm_id.clone(), a))
            .collect())
    }

    fn err(&self, cause: rusqlite::Error) -> JournalError {
        JournalError::Sqlite {
            path: self.path.clone(),
            cause,
        }
    }

    /// Commits `alarm`: a new id, or a higher revision of one already there (which replaces
    /// it, to be published again); false when that id is there at this or a higher revision
    /// (nothing written).
    ///
    /// The alarm's evidence images go in with it, in one transaction; a revision, which
    /// carries the same windows, adds none.
    pub fn commit(&mut self, alarm: &Alarm) -> Result<bool, JournalError> {
        let record = serde_json::to_string(alarm).expect("alarms serialise");
        let path = self.path.clone();
        let err = |cause| JournalError::Sqlite {
            path: path.clone(),
            cause,
        };
        let tx = self.conn.transaction().map_err(err)?;
        let n = tx
            .execute(
                "INSERT INTO alarms (id, time_s, record) VALUES (?1, ?2, ?3)
                 ON CONFLICT(id) DO UPDATE SET record = excluded.record, published = 0
                 WHERE coalesce(json_extract(alarms.record, '$.revision'), 0) < ?4",
                params![alarm.id, alarm.time_s, record, alarm.revision],
            )
            .map_err(err)?;
        // A revision carries the same windows: kept once (the first commit's).
        if n == 1 {
            for e in alarm.evidence.iter().map(|e| EvidenceRow::from(&**e)) {
                tx.execute(
                    "INSERT OR IGNORE INTO evidence
                     (alarm_id, channel, start_m, end_m, tss, confidence, png)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                    params![
                        alarm.id,
                        e.channel,
                        e.start_m,
                        e.end_m,
                        e.tss,
                        e.confidence,
                        e.png
                    ],
                )
                .map_err(err)?;
            }
        }
        tx.commit().map_err(err)?;
        Ok(n == 1)
    }

    /// The evidence images of the alarms seen at or after `since_s` (as [`Journal::since`]),
    /// by alarm id, in channel order (none in a journal older than evidence).
    pub fn evidence_since(
        &self,
        since_s: f64,
    ) -> Result<std::collections::HashMap<String, Vec<EvidenceRow>>, JournalError> {
        let mut out = std::collections::HashMap::<String, Vec<EvidenceRow>>::new();
        if !self.has_table("evidence")? {
            return Ok(out);
        }
        let mut stmt = self
            .conn
            .prepare(
                "SELECT alarm_id, channel, start_m, end_m, tss, confidence, png FROM evidence
                 WHERE alarm_id IN (SELECT id FROM alarms WHERE time_s >= ?1)
                 ORDER BY alarm_id, channel",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map(params![since_s], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    EvidenceRow {
                        channel: r.get(1)?,
                        start_m: r.get(2)?,
                        end_m: r.get(3)?,
                        tss: r.get(4)?,
                        confidence: r.get(5)?,
                        png: r.get(6)?,
                    },
                ))
            })
            .map_err(|e| self.err(e))?;
        for row in rows {
            let (id, e) = row.map_err(|e| self.err(e))?;
            out.entry(id).or_default().push(e);
        }
        Ok(out)
    }

    /// Commits a vehicle alarm; false when one with its id is already there.
    pub fn commit_vehicle(&mut self, alarm: &VehicleAlarm) -> Result<bool, JournalError> {
        let record = serde_json::to_string(alarm).expect("vehicle alarms serialise");
        let n = self
            .conn
            .execute(
                "INSERT OR IGNORE INTO vehicle_alarms (id, time_s, record) VALUES (?1, ?2, ?3)",
                params![alarm.id, alarm.time_s, record],
            )
            .map_err(|e| self.err(e))?;
        Ok(n == 1)
    }

    /// Commits a stretch of a run's coverage; false when one with its id is already there.
    pub fn commit_coverage(&mut self, s: &crate::coverage::Stretch) -> Result<bool, JournalError> {
        let record = serde_json::to_string(s).expect("stretches serialise");
        let n = self
            .conn
            .execute(
                "INSERT OR IGNORE INTO coverage (id, time_s, record) VALUES (?1, ?2, ?3)",
                params![s.id, s.time_s, record],
            )
            .map_err(|e| self.err(e))?;
        Ok(n == 1)
    }

    /// The coverage closed at or after `since_s`, in commit order (none in a journal older
    /// than coverage).
    pub fn coverage_since(
        &self,
        since_s: f64,
    ) -> Result<Vec<crate::coverage::Stretch>, JournalError> {
        if !self.has_table("coverage")? {
            return Ok(Vec::new());
        }
        self.select(
            "SELECT seq, record FROM coverage WHERE time_s >= ?1 ORDER BY seq",
            since_s,
        )
    }

    /// Vehicle alarms raised at or after `since_s`, in commit order (none in a journal
    /// written before vehicle alarms existed).
    pub fn vehicle_since(&self, since_s: f64) -> Result<Vec<VehicleAlarm>, JournalError> {
        if !self.has_table("vehicle_alarms")? {
            return Ok(Vec::new());
        }
        self.select(
            "SELECT seq, record FROM vehicle_alarms WHERE time_s >= ?1 ORDER BY seq",
            since_s,
        )
    }

    /// Records the counters of the run `source` that started at `started_s` (Unix seconds),
    /// as of `time_s`: each call replaces the run's previous record.
    pub fn record_health(
        &mut self,
        source: &str,
        started_s: f64,
        time_s: f64,
        summary: &crate::counters::Summary,
    ) -> Result<(), JournalError> {
        let record = serde_json::to_string(summary).expect("summaries serialise");
        self.conn
            .execute(
                "INSERT INTO health (source, started_s, time_s, record) VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT(source, started_s) DO UPDATE SET time_s = excluded.time_s,
                 record = excluded.record",
                params![source, started_s, time_s, record],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// The runs whose counters were last recorded at or after `since_s`, oldest first (none
    /// in a journal older than them).
    pub fn health_since(&self, since_s: f64) -> Result<Vec<RunHealth>, JournalError> {
        if !self.has_table("health")? {
            return Ok(Vec::new());
        }
        let mut stmt = self
            .conn
            .prepare(
                "SELECT source, started_s, time_s, record, rowid FROM health WHERE time_s >= ?1
                 ORDER BY started_s",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map(params![since_s], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, f64>(1)?,
                    r.get::<_, f64>(2)?,
                    r.get::<_, String>(3)?,
                    r.get::<_, i64>(4)?,
                ))
            })
            .map_err(|e| self.err(e))?;
        let mut out = Vec::new();
        for row in rows {
            let (source, started_s, time_s, text, seq) = row.map_err(|e| self.err(e))?;
            let counters = serde_json::from_str(&text).map_err(|cause| JournalError::Record {
                path: self.path.clone(),
                seq,
                cause,
            })?;
            out.push(RunHealth {
                source,
                started_s,
                time_s,
                counters,
            });
        }
        Ok(out)
    }

    /// The oldest record the uplink has still to send, as the JSON-lines log has it (with its
    /// `target`), or `None` when the broker has acknowledged them all.
    pub fn next_to_uplink(&self) -> Result<Option<(UplinkKey, Vec<u8>)>, JournalError> {
        let row = self
            .conn
            .query_row(&format!("{TO_UPLINK} ORDER BY 4, 6, 2 LIMIT 1"), [], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, String>(4)?,
                ))
            })
            .optional()
            .map_err(|e| self.err(e))?;
        let Some((target, seq, revision, text)) = row else {
            return Ok(None);
        };
        let target = match target.as_str() {
            "track" => "track",
            "vehicle" => "vehicle",
            _ => "coverage",
        };
        let mut record: serde_json::Value =
            serde_json::from_str(&text).map_err(|cause| JournalError::Record {
                path: self.path.clone(),
                seq,
                cause,
            })?;
        let Some(fields) = record.as_object_mut() else {
            return Err(JournalError::Record {
                path: self.path.clone(),
                seq,
                cause: serde::de::Error::custom("the record is not a JSON object"),
            });
        };
        fields.insert("target".into(), target.into());
        Ok(Some((
            UplinkKey {
                target,
                seq,
                revision,
            },
            serde_json::to_vec(&record).expect("JSON serialises"),
        )))
    }

    /// Records the broker's acknowledgement of `key`.
    pub fn mark_uplinked(&mut self, key: &UplinkKey) -> Result<(), JournalError> {
        let sql = match key.target {
            "track" => {
                "UPDATE alarms SET uplinked_revision = max(coalesce(uplinked_revision, -1), ?2)
                 WHERE seq = ?1"
            }
            "vehicle" => "UPDATE vehicle_alarms SET uplinked = 1 WHERE seq = ?1 AND ?2 >= 0",
            _ => "UPDATE coverage SET uplinked = 1 WHERE seq = ?1 AND ?2 >= 0",
        };
        self.conn
            .execute(sql, params![key.seq, key.revision])
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// How many records the uplink has still to send.
    pub fn waiting_to_uplink(&self) -> Result<u64, JournalError> {
        self.conn
            .query_row(&format!("SELECT count(*) FROM ({TO_UPLINK})"), [], |r| {
                r.get::<_, i64>(0)
            })
            .map(|n| n as u64)
            .map_err(|e| self.err(e))
    }

    /// Marks `id` published.
    pub fn mark_published(&mut self, id: &str) -> Result<(), JournalError> {
        self.conn
            .execute("UPDATE alarms SET published = 1 WHERE id = ?1", params![id])
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Whether `id` was already published.
    pub fn is_published(&self, id: &str) -> Result<Option<bool>, JournalError> {
        self.conn
            .query_row(
                "SELECT published FROM alarms WHERE id = ?1",
                params![id],
                |r| r.get::<_, i64>(0),
            )
            .optional()
            .map(|o| o.map(|p| p != 0))
            .map_err(|e| self.err(e))
    }

    fn select<T: serde::de::DeserializeOwned>(
        &self,
        sql: &str,
        arg: f64,
    ) -> Result<Vec<T>, JournalError> {
        let mut stmt = self.conn.prepare(sql).map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map(params![arg], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?))
            })
            .map_err(|e| self.err(e))?;
        let mut out = Vec::new();
        for row in rows {
            let (seq, text) = row.map_err(|e| self.err(e))?;
            out.push(
                serde_json::from_str(&text).map_err(|cause| JournalError::Record {
                    path: self.path.clone(),
                    seq,
                    cause,
                })?,
            );
        }
        Ok(out)
    }

    /// Alarms committed but not marked published, oldest first.
    pub fn unpublished(&self) -> Result<Vec<Alarm>, JournalError> {
        self.select(
            "SELECT seq, record FROM alarms WHERE published = 0 AND time_s >= ?1 ORDER BY seq",
            f64::MIN,
        )
    }

    /// Alarms seen at or after `since_s` (Unix seconds), in commit order.
    pub fn since(&self, since_s: f64) -> Result<Vec<Alarm>, JournalError> {
        self.select(
            "SELECT seq, record FROM alarms WHERE time_s >= ?1 ORDER BY seq",
            since_s,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::alarm::Rail;

    fn alarm(id: &str, t: f64) -> Alarm {
        Alarm {
            time_utc: axlewatch_wire::utc::rfc3339(t),
            time_s: t,
            position_sigma_m: 0.4,
            speed_mps: 12.0,
            rail: Rail::Right,
            probabilities: [0.1; 10],
            ..Alarm::for_test(id, 12.5)
        }
    }

    #[test]
    fn commits_once_survives_reopen_and_tracks_publication() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("j.db");
        {
            let mut j = Journal::open(&p).unwrap();
            assert!(j.commit(&alarm("a", 10.0)).unwrap());
            assert!(!j.commit(&alarm("a", 10.0)).unwrap());
            assert!(j.commit(&alarm("b", 20.0)).unwrap());
            j.mark_published("a").unwrap();
        }
        let j = Journal::open(&p).unwrap();
        assert_eq!(
            j.since(0.0).unwrap(),
            vec![alarm("a", 10.0), alarm("b", 20.0)]
        );
        assert_eq!(j.since(15.0).unwrap().len(), 1);
        assert_eq!(j.unpublished().unwrap(), vec![alarm("b", 20.0)]);
        assert_eq!(j.is_published("a").unwrap(), Some(true));
        assert_eq!(j.is_published("zz").unwrap(), None);
        let r = Journal::open_existing(&p).unwrap();
        assert_eq!(r.since(0.0).unwrap().len(), 2);
    }

    #[test]
    fn a_higher_revision_replaces_the_alarm_and_is_published_again() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(&dir.path().join("j.db")).unwrap();
        let first = alarm("a", 10.0);
        assert!(j.commit(&first).unwrap());
        j.mark_published("a").unwrap();
        let revised = Alarm {
            revision: 2,
            lat: 31.20001,
            route_chainage_m: Some(1012.5),
            ..first.clone()
        };
        assert!(j.commit(&revised).unwrap());
        assert_eq!(j.is_published("a").unwrap(), Some(false));
        assert_eq!(j.unpublished().unwrap(), vec![revised.clone()]);
        // An older or the same revision arriving late changes nothing.
        assert!(!j.commit(&first).unwrap());
        assert!(!j.commit(&revised).unwrap());
        assert_eq!(j.since(0.0).unwrap(), vec![revised]);
    }

    #[test]
    fn the_uplink_gets_each_record_oldest_first_and_a_revision_again_until_acknowledged() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(&dir.path().join("j.db")).unwrap();
        let (a, b) = (alarm("a", 10.0), alarm("b", 5.0));
        j.commit(&a).unwrap();
        j.commit(&b).unwrap();
        assert_eq!(j.waiting_to_uplink().unwrap(), 2);
        let next = |j: &Journal| {
            j.next_to_uplink().unwrap().map(|(k, p)| {
                let v: serde_json::Value = serde_json::from_slice(&p).unwrap();
                (
                    k,
                    v["id"].as_str().unwrap().to_string(),
                    v["target"].clone(),
                )
            })
        };
        // Oldest first (b was raised earlier), as the JSON-lines record with its target.
        let (key, id, target) = next(&j).unwrap();
        assert_eq!(
            (id.as_str(), key.target(), target),
            ("b", "track", "track".into())
        );
        // Not acknowledged: the same again.
        assert_eq!(next(&j).unwrap().0, key);
        j.mark_uplinked(&key).unwrap();
        let (key, id, _) = next(&j).unwrap();
        assert_eq!(id, "a");
        j.mark_uplinked(&key).unwrap();
        assert!(next(&j).is_none());
        // A better position for a: sent again, at its new revision, once.
        j.commit(&Alarm {
            revision: 1,
            ..a.clone()
        })
        .unwrap();
        let (key, id, _) = next(&j).unwrap();
        assert_eq!((id.as_str(), j.waiting_to_uplink().unwrap()), ("a", 1));
        j.mark_uplinked(&key).unwrap();
        assert!(next(&j).is_none());
        assert_eq!(j.waiting_to_uplink().unwrap(), 0);
    }

    #[test]
    fn an_alarms_evidence_goes_in_with_it_once() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(&dir.path().join("j.db")).unwrap();
        let cfg = crate::wps::FeatureConfig::default();
        let window = |channel: u8| {
            let f = vec![0.5f32; cfg.scales * cfg.columns];
            std::sync::Arc::new(crate::evidence::WindowEvidence::of(
                &f,
                &cfg,
                channel,
                (10.0, 16.4),
                (2, 0.8),
                12.5,
            ))
        };
        let first = Alarm {
            evidence: vec![window(1), window(3)],
            ..alarm("a", 10.0)
        };
        assert!(j.commit(&first).unwrap());
        assert!(j.commit(&alarm("b", 20.0)).unwrap());
        // A revision carries the same windows: no second row of any.
        let revised = Alarm {
            revision: 1,
            ..first.clone()
        };
        assert!(j.commit(&revised).unwrap());
        let e = j.evidence_since(0.0).unwrap();
        assert_eq!(e.keys().collect::<Vec<_>>(), vec!["a"], "b has none");
        // Only of the alarms asked for: a at 10 s is before 15 s.
        assert!(j.evidence_since(15.0).unwrap().is_empty());
        let a = &e["a"];
        assert_eq!(a.iter().map(|r| r.channel).collect::<Vec<_>>(), vec![1, 3]);
        assert_eq!((a[0].start_m, a[0].end_m, a[0].tss), (10.0, 16.4, 2));
        assert!((a[0].confidence - 0.8).abs() < 1e-6);
        assert_eq!(a[0].png, first.evidence[0].png());
        assert!(a[0].png.starts_with(b"\x89PNG"));
    }

    #[test]
    fn a_runs_counters_are_one_row_that_its_later_records_replace() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(&dir.path().join("j.db")).unwrap();
        let c = crate::counters::Counters::default();
        let summary = |frames: u64| {
            c.frames.store(frames, std::sync::atomic::Ordering::Relaxed);
            crate::counters::Summary::of(&c, 1.0)
        };
        j.record_health("run-a", 100.0, 160.0, &summary(10))
            .unwrap();
        j.record_health("run-a", 100.0, 220.0, &summary(25))
            .unwrap();
        j.record_health("run-b", 500.0, 560.0, &summary(7)).unwrap();
        let h = j.health_since(0.0).unwrap();
        let got: Vec<_> = h
            .iter()
            .map(|r| (r.source.as_str(), r.time_s, r.counters["frames"].as_u64()))
            .collect();
        assert_eq!(
            got,
            vec![("run-a", 220.0, Some(25)), ("run-b", 560.0, Some(7))]
        );
        assert_eq!(j.health_since(300.0).unwrap().len(), 1);
    }

    fn ack(id: &str, verdict: FieldVerdict, t: f64) -> Ack {
        Ack {
            alarm_id: id.into(),
            verdict,
            note: (verdict == FieldVerdict::False).then(|| "nothing at the spot".into()),
            time_utc: axlewatch_wire::utc::rfc3339(t),
            time_s: t,
        }
    }

    #[test]
    fn verdicts_are_rows_of_their_own_and_name_only_known_alarms() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("j.db");
        let mut j = Journal::open(&p).unwrap();
        j.commit(&alarm("a", 10.0)).unwrap();
        j.commit(&alarm("b", 20.0)).unwrap();
        j.acknowledge(&ack("a", FieldVerdict::Confirmed, 100.0))
            .unwrap();
        j.acknowledge(&ack("b", FieldVerdict::False, 110.0))
            .unwrap();
        j.acknowledge(&ack("a", FieldVerdict::Repaired, 200.0))
            .unwrap();
        let e = j
            .acknowledge(&ack("zz", FieldVerdict::False, 1.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"zz\"") && e.contains("j.db"), "{e}");
        // The alarms are as they were; every verdict is kept, the latest one counts.
        assert_eq!(
            j.since(0.0).unwrap(),
            vec![alarm("a", 10.0), alarm("b", 20.0)]
        );
        let r = Journal::open_existing(&p).unwrap();
        assert_eq!(r.verdicts().unwrap().len(), 3);
        let latest = r.latest_verdicts().unwrap();
        assert_eq!(latest["a"].verdict, FieldVerdict::Repaired);
        assert_eq!(latest["b"], ack("b", FieldVerdict::False, 110.0));
    }

    #[test]
    fn an_older_journal_is_migrated_and_a_newer_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("old.db");
        {
            // As the first journals were written: no verdicts, no version.
            let c = Connection::open(&p).unwrap();
            c.execute_batch(
                "CREATE TABLE alarms (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE,
                 time_s REAL NOT NULL, record TEXT NOT NULL, published INTEGER NOT NULL DEFAULT 0);",
            )
            .unwrap();
            let record = serde_json::to_string(&alarm("a", 10.0)).unwrap();
            c.execute(
                "INSERT INTO alarms (id, time_s, record) VALUES ('a', 10.0, ?1)",
                params![record],
            )
            .unwrap();
        }
        let r = Journal::open_existing(&p).unwrap();
        assert!(r.verdicts().unwrap().is_empty() && r.vehicle_since(0.0).unwrap().is_empty());
        drop(r);
        let mut j = Journal::open(&p).unwrap();
        j.acknowledge(&ack("a", FieldVerdict::Confirmed, 50.0))
            .unwrap();
        assert_eq!(j.since(0.0).unwrap(), vec![alarm("a", 10.0)]);
        // The old row's fields are columns now, as a new one's are.
        assert!(j.commit(&alarm("b", 20.0)).unwrap());
        let cols: Vec<(i64, String, f64, Option<f64>)> = j
            .conn
            .prepare("SELECT tss, rail, chainage_m, route_chainage_m FROM alarms ORDER BY seq")
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(cols, vec![(2, "right".into(), 12.5, None); 2]);
        let version: i64 = j
            .conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION);
        j.conn
            .pragma_update(None, "user_version", SCHEMA_VERSION + 1)
            .unwrap();
        drop(j);
        for e in [
            Journal::open(&p).err().unwrap().to_string(),
            Journal::open_existing(&p).err().unwrap().to_string(),
        ] {
            assert!(
                e.contains("old.db") && e.contains(&format!("version {}", SCHEMA_VERSION + 1)),
                "{e}"
            );
        }
    }

    #[test]
    fn errors_name_the_file() {
        let e = Journal::open(Path::new("/nonexistent/dir/j.db"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/nonexistent/dir/j.db"), "{e}");
    }
}
