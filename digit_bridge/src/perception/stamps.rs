//! What a stream's headers say about its clock and its losses, checked against ours.
//!
//! * **The stamps' unit.** `timestamp-mono` should be float seconds (the manual's clock
//!   conventions and a lab client agree; no source states it). Over the first
//!   [`STAMP_FRAMES`] frames its advance is compared with the local clock's between their
//!   receipts: within 20 % it is seconds; otherwise the stream is named (milliseconds and
//!   nanoseconds are recognised by their ratio), never silently mis-timed. The verdict is
//!   given once; a stream whose stamps stand still is named too.
//! * **`timestamp-utc`**: its mean offset from the local clock (the robot's clock is
//!   GPS-disciplined and may drift without a fix).
//! * **`count`**: the robot's frame counter; a gap is frames the robot dropped before sending
//!   (counted), a counter that goes back is a restarted stream (not a gap).

/// Frames over which the stamps' advance is compared with the local clock's.
pub const STAMP_FRAMES: u32 = 20;

/// The stamps' unit, as the first frames tell it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "unit", rename_all = "snake_case")]
pub enum StampUnit {
    /// `timestamp-mono` advanced within 20 % of the local clock.
    Seconds { per_local_second: f64 },
    /// It did not: by how much it advanced per local second.
    NotSeconds { per_local_second: f64 },
    /// It did not advance at all.
    StandingStill,
}

impl std::fmt::Display for StampUnit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            StampUnit::Seconds { per_local_second } => {
                write!(f, "seconds ({per_local_second:.3} per local second)")
            }
            StampUnit::NotSeconds {
                per_local_second: r,
            } => {
                let guess = [
                    (1e3, "milliseconds"),
                    (1e6, "microseconds"),
                    (1e9, "nanoseconds"),
                ]
                .into_iter()
                .find(|(k, _)| (r / k - 1.0).abs() <= 0.2)
                .map_or(String::new(), |(_, u)| format!(": {u}?"));
                write!(
                    f,
                    "not seconds: timestamp-mono advanced {r:.4} per local second{guess}"
                )
            }
            StampUnit::StandingStill => f.write_str("timestamp-mono stands still"),
        }
    }
}

/// A stream's clock and losses, frame by frame (sans-IO: fed the header's fields and the
/// local receipt time in seconds).
#[derive(Debug, Clone, Default)]
pub struct HeaderClock {
    first: Option<(f64, f64)>,
    frames: u32,
    pub unit: Option<StampUnit>,
    last_count: Option<u64>,
    /// Frames the robot's counter skipped.
    pub dropped_by_robot: u64,
    utc_sum: f64,
    utc_n: u64,
}

impl HeaderClock {
    /// One frame: its `timestamp-mono`, `timestamp-utc` and `count`, received at `local_s`
    /// (monotonic) with the local wall clock at `local_utc_s`. Returns the unit's verdict the
    /// one time it is given.
    pub fn frame(
        &mut self,
        mono: Option<f64>,
        utc: Option<f64>,
        count: Option<u64>,
        local_s: f64,
        local_utc_s: f64,
    ) -> Option<StampUnit> {
        if let Some(c) = count {
            if let Some(last) = self.last_count
                && c > last
            {
                self.dropped_by_robot += c - last - 1;
            }
            self.last_count = Some(c);
        }
        if let Some(u) = utc {
            self.utc_sum += u - local_utc_s;
            self.utc_n += 1;
        }
        let mono = mono?;
        if self.unit.is_some() {
            return None;
        }
        let Some((m0, l0)) = self.first else {
            self.first = Some((mono, local_s));
            return None;
        };
        self.frames += 1;
        if self.frames < STAMP_FRAMES || local_s - l0 <= 0.0 {
            return None;
        }
        let ratio = (mono - m0) / (local_s - l0);
        let unit = if mono == m0 {
            StampUnit::StandingStill
        } else if (ratio - 1.0).abs() <= 0.2 {
            StampUnit::Seconds {
                per_local_second: ratio,
            }
        } else {
            StampUnit::NotSeconds {
                per_local_second: ratio,
            }
        };
        self.unit = Some(unit);
        Some(unit)
    }

    /// The mean of `timestamp-utc` minus the local wall clock (s), if the robot sends it.
    pub fn utc_offset_s(&self) -> Option<f64> {
        (self.utc_n > 0).then(|| self.utc_sum / self.utc_n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` frames at 10 Hz of local time whose stamps advance `k` per local second.
    fn feed(k: f64, n: u32) -> HeaderClock {
        let mut c = HeaderClock::default();
        for i in 0..n {
            let t = f64::from(i) * 0.1;
            c.frame(
                Some(100.0 + k * t),
                Some(1e9 + t + 2.5),
                Some(u64::from(i)),
                t,
                1e9 + t,
            );
        }
        c
    }

    #[test]
    fn seconds_are_told_from_milliseconds_and_a_stamp_that_stands_still() {
        let c = feed(1.02, 21);
        assert!(
            matches!(c.unit, Some(StampUnit::Seconds { .. })),
            "{:?}",
            c.unit
        );
        assert!(feed(1.02, 20).unit.is_none(), "not before 20 frames");
        let ms = feed(1000.0, 21).unit.unwrap();
        assert!(matches!(ms, StampUnit::NotSeconds { .. }));
        assert!(ms.to_string().contains("milliseconds?"), "{ms}");
        // A simulator at 20 x real time: not wall-clock seconds, named, no unit guessed.
        let fast = feed(20.0, 21).unit.unwrap();
        assert!(
            fast.to_string()
                .starts_with("not seconds: timestamp-mono advanced 20.0000"),
            "{fast}"
        );
        assert_eq!(feed(0.0, 21).unit, Some(StampUnit::StandingStill));
        assert!((feed(1.0, 21).utc_offset_s().unwrap() - 2.5).abs() < 1e-6);
    }

    #[test]
    fn count_gaps_are_the_robots_drops_and_a_restart_is_not_one() {
        let mut c = HeaderClock::default();
        for (i, n) in [5u64, 6, 9, 10, 0, 1].into_iter().enumerate() {
            c.frame(None, None, Some(n), i as f64, 0.0);
        }
        assert_eq!(c.dropped_by_robot, 2);
    }
}
