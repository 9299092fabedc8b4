//! Inputs that go silent: an accelerometer channel, the odometry, the GNSS fix. Each is
//! reported once when it falls silent and once when it is heard again, so the log says which
//! sensor to look at and since when — a dead sensor otherwise shows only as fewer windows.

use crate::features::LastHeard;

/// An accelerometer channel unheard this long is silent (blocks come every ~3 ms).
pub const CHANNEL_SILENT_S: f64 = 1.0;
/// The odometry unheard this long is silent (it comes at 100 Hz): windows get no chainage.
pub const ODOMETRY_SILENT_S: f64 = 1.0;
/// No valid fix for this long is a lost GNSS fix (fixes come at 10 Hz): positions are
/// dead-reckoned from the odometer.
pub const GNSS_LOST_S: f64 = 5.0;

/// The accelerometer channels heard so far: bit c for channel c.
pub fn heard_channels(heard: &LastHeard) -> u8 {
    (0..8)
        .filter(|&c| heard.channels.get(c).is_some_and(Option::is_some))
        .fold(0, |m, c| m | 1 << c)
}

/// One of the inputs watched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// Accelerometer channel 0..=7 (`2 × (axle − 1) + side`).
    Channel(u8),
    /// The wheel tachometer.
    Odometry,
    /// A valid GNSS fix.
    GnssFix,
}

/// An input fell silent, or was heard again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// Which.
    pub input: Input,
    /// True: it fell silent; false: it is heard again.
    pub silent: bool,
    /// When it was last heard before the silence, host s.
    pub last_heard_s: f64,
    /// How long it has been silent, s (when heard again: how long it was).
    pub silent_s: f64,
}

/// Which inputs are silent now, from when each was last heard.
#[derive(Debug, Clone, Default)]
pub struct InputWatch {
    /// For each silent input, when it was last heard.
    silent: Vec<(Input, f64)>,
    /// Silences reported so far.
    pub silences: u64,
}

impl InputWatch {
    /// The accelerometer channels silent now: bit c for channel c.
    pub fn silent_channels(&self) -> u8 {
        self.silent.iter().fold(0, |m, (i, _)| match i {
            Input::Channel(c) if *c < 8 => m | 1 << c,
            _ => m,
        })
    }

    /// The changes since the last check, at host time `now_s`. An input never heard is not
    /// watched (a car with four channels has no channel 5).
    pub fn check(&mut self, now_s: f64, heard: &LastHeard) -> Vec<Change> {
        let mut inputs: Vec<(Input, Option<f64>, f64)> = heard
            .channels
            .iter()
            .enumerate()
            .map(|(ch, t)| (Input::Channel(ch as u8), *t, CHANNEL_SILENT_S))
            .collect();
        inputs.push((Input::Odometry, heard.odometry, ODOMETRY_SILENT_S));
        inputs.push((Input::GnssFix, heard.gnss_fix, GNSS_LOST_S));
        let mut changes = Vec::new();
        for (input, last, limit) in inputs {
            let Some(last) = last else { continue };
            let known = self.silent.iter().position(|(i, _)| *i == input);
            match (known, now_s - last > limit) {
                (None, true) => {
                    self.silent.push((input, last));
                    self.silences += 1;
                    changes.push(Change {
                        input,
                        silent: true,
                        last_heard_s: last,
                        silent_s: now_s - last,
                    });
                }
                (Some(k), false) => {
                    let (_, since) = self.silent.swap_remove(k);
                    changes.push(Change {
                        input,
                        silent: false,
                        last_heard_s: since,
                        silent_s: last - since,
                    });
                }
                _ => {}
            }
        }
        changes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_silence_is_reported_once_when_it_starts_and_once_when_it_ends() {
        let mut w = InputWatch::default();
        let mut heard = LastHeard::default();
        heard.channels[2] = Some(10.0);
        heard.channels[3] = Some(10.0);
        heard.odometry = Some(10.0);
        heard.gnss_fix = Some(10.0);
        assert!(w.check(10.5, &heard).is_empty());
        // Channel 2 stops at 10 s; the others go on.
        let at = |t: f64, heard: &mut LastHeard| {
            heard.channels[3] = Some(t);
            heard.odometry = Some(t);
            heard.gnss_fix = Some(t);
        };
        at(11.2, &mut heard);
        let c = w.check(11.2, &heard);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!((c[0].input, c[0].silent), (Input::Channel(2), true));
        assert!((c[0].silent_s - 1.2).abs() < 1e-9);
        assert_eq!(w.silent_channels(), 1 << 2);
        assert_eq!(heard_channels(&heard), 0b1100);
        at(13.0, &mut heard);
        assert!(w.check(13.0, &heard).is_empty(), "reported once");
        heard.channels[2] = Some(14.0);
        at(14.0, &mut heard);
        let c = w.check(14.0, &heard);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!((c[0].input, c[0].silent), (Input::Channel(2), false));
        assert!((c[0].silent_s - 4.0).abs() < 1e-9);
        assert_eq!(w.silent_channels(), 0);
        assert_eq!(w.silences, 1);
        // A fix lost for 5 s is a lost fix; under that, a gap.
        heard.channels[2] = Some(18.0);
        heard.channels[3] = Some(18.0);
        heard.odometry = Some(18.0);
        let c = w.check(18.0, &heard);
        assert!(c.is_empty(), "{c:?}");
        heard.channels[2] = Some(19.5);
        heard.channels[3] = Some(19.5);
        heard.odometry = Some(19.5);
        // Channels never heard are not watched.
        let c = w.check(19.5, &heard);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!((c[0].input, c[0].silent), (Input::GnssFix, true));
        assert_eq!(c[0].last_heard_s, 14.0);
        // A fix again: back, after the 6 s it was lost; not a silent channel meanwhile.
        assert_eq!(w.silent_channels(), 0);
        heard.gnss_fix = Some(20.0);
        let c = w.check(20.0, &heard);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!((c[0].input, c[0].silent), (Input::GnssFix, false));
        assert!((c[0].silent_s - 6.0).abs() < 1e-9);
        assert!(w.check(20.1, &heard).is_empty(), "reported once");
    }
}
