//! The robot's stamps against this computer's clock, frame by frame: a jump back (a robot
//! that restarted) ends the walk; a stamp ahead of our clock's advance is refused; a stream
//! whose stamps stand still is named and counted. Invariant: neither a frame ahead nor one
//! back moves the latest stamp, so neither advances ageing.

/// Stamps may go back by this much (s) across streams (a LiDAR sweep's stamp and a camera
/// frame's) before the robot is taken to have restarted.
pub(super) const STAMPS_BACK_S: f64 = 1.0;

/// Whether `stamp` (s, of `stream`) lies more than `STAMPS_BACK_S` before the latest stamp
/// mapped (a restarted robot: its `world` reset too, so the map is no longer its own), said;
/// else `latest` keeps the newest.
pub(super) fn stamps_back(latest: &mut Option<f64>, stream: &str, stamp: f64) -> Option<String> {
    match *latest {
        Some(l) if stamp < l - STAMPS_BACK_S => Some(format!(
            "{stream}'s stamps went back {:.1} s (to {stamp:.3} s from {l:.3} s): the robot restarted? Its `world` is no longer the map's: nothing more is mapped",
            l - stamp
        )),
        _ => {
            *latest = Some(latest.map_or(stamp, |l| l.max(stamp)));
            None
        }
    }
}

/// A stamp may run ahead of our clock's advance since the first frame by this much (s)
/// before its frame is refused: a robot clock that jumps forward would otherwise age every
/// cell at once, and what it stamps is not when it was seen.
pub(super) const STAMPS_AHEAD_S: f64 = 1.0;

/// The robot's stamps against our clock: the latest mapped (`stamps_back`), the first with
/// when it came (the anchor for `STAMPS_AHEAD_S`), and the frames refused as ahead; each
/// stream's latest, and the frames stamped no later than their stream's last (`still`).
#[derive(Debug, Default)]
pub(super) struct Stamps {
    latest: Option<f64>,
    anchor: Option<(f64, std::time::Instant)>,
    pub(super) ahead: u64,
    streams: std::collections::BTreeMap<String, f64>,
    pub(super) still: u64,
    /// The streams whose stamps were said to stand still.
    still_said: std::collections::BTreeSet<String>,
}

/// What `Stamps::check` says of a frame.
#[derive(Debug, PartialEq)]
pub(super) enum StampSays {
    Map,
    /// Stamped no later than its stream's last frame: mapped (its points are new) and counted,
    /// but its stamp advances no ageing; said the first time for its stream.
    Still(Option<String>),
    /// Stamped more than `STAMPS_AHEAD_S` ahead of our clock: not mapped, counted (said the
    /// first time).
    Ahead(String),
    /// Stamped more than `STAMPS_BACK_S` back: the robot restarted.
    Back(String),
}

impl Stamps {
    /// A frame of `stream` stamped `stamp` (s, the robot's clock), received at `received`.
    /// Neither a frame ahead nor one back moves the latest stamp, so neither advances ageing.
    pub(super) fn check(
        &mut self,
        stream: &str,
        stamp: f64,
        received: std::time::Instant,
    ) -> StampSays {
        let (s0, t0) = *self.anchor.get_or_insert((stamp, received));
        let ours = received.saturating_duration_since(t0).as_secs_f64();
        let ahead = (stamp - s0) - ours;
        if ahead > STAMPS_AHEAD_S {
            self.ahead += 1;
            return StampSays::Ahead(format!(
                "{stream}'s stamp {stamp:.3} s runs {ahead:.1} s ahead of this computer's clock since the first frame: the frame is refused (not mapped, and ageing does not advance)"
            ));
        }
        if let Some(why) = stamps_back(&mut self.latest, stream, stamp) {
            return StampSays::Back(why);
        }
        match self.streams.get_mut(stream) {
            Some(last) if stamp <= *last => {
                self.still += 1;
                let first = self.still_said.insert(stream.to_string());
                StampSays::Still(first.then(|| format!(
                    "{stream}'s stamps stand still (frame stamped {stamp:.3} s, not after its last, {last:.3} s): its frames are mapped but age nothing; such frames are counted in the report"
                )))
            }
            Some(last) => {
                *last = stamp;
                StampSays::Map
            }
            None => {
                self.streams.insert(stream.to_string(), stamp);
                StampSays::Map
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// Stamps that jitter across streams pass; a jump back of more than a second (a restarted
    /// robot) is named, and leaves the latest as it was.
    #[test]
    fn stamps_that_go_back_more_than_a_second_are_named() {
        let mut latest = None;
        for t in [100.0, 100.1, 99.95, 100.2, 99.3] {
            assert_eq!(stamps_back(&mut latest, "lidar", t), None, "{t}");
        }
        assert_eq!(latest, Some(100.2));
        let why = stamps_back(&mut latest, "forward-tis-dfm27up/depth/points", 3.0).unwrap();
        assert!(
            why.contains("went back 97.2 s") && why.contains("restarted"),
            "{why}"
        );
        assert_eq!(latest, Some(100.2));
    }

    /// A frame stamped more than 1 s ahead of our clock's advance since the first is refused
    /// and counted, and moves nothing: the next frame on time is mapped, and a jump back is
    /// still measured from the latest frame mapped.
    #[test]
    fn a_frame_stamped_ahead_of_our_clock_is_refused_and_counted() {
        let t0 = std::time::Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut st = Stamps::default();
        assert_eq!(st.check("lidar", 100.0, at(0.0)), StampSays::Map);
        assert_eq!(
            st.check("lidar", 100.9, at(0.1)),
            StampSays::Map,
            "0.8 s ahead"
        );
        let StampSays::Ahead(why) = st.check("lidar", 105.0, at(0.2)) else {
            panic!("a stamp 4.8 s ahead was mapped")
        };
        assert!(
            why.contains("4.8 s ahead") && why.contains("refused"),
            "{why}"
        );
        assert_eq!(st.ahead, 1);
        // The refused frame moved nothing: 100.3 s is not 4.7 s back; a jump back counts from
        // 100.9 s, the latest mapped.
        assert_eq!(st.check("depth", 100.3, at(0.3)), StampSays::Map);
        assert_eq!(st.check("back-depth", 99.95, at(0.4)), StampSays::Map);
        assert!(matches!(
            st.check("lidar", 99.8, at(0.5)),
            StampSays::Back(_)
        ));
        assert_eq!(st.ahead, 1);
    }

    /// A stream whose stamps stand still is named once and its frames counted (they are
    /// mapped: their points are new); another stream's stamps run on; a stream that moves on
    /// again is mapped as before.
    #[test]
    fn a_stream_whose_stamps_stand_still_is_named_once_and_counted() {
        let t0 = std::time::Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut st = Stamps::default();
        assert_eq!(st.check("depth", 10.0, at(0.0)), StampSays::Map);
        let StampSays::Still(Some(why)) = st.check("depth", 10.0, at(0.1)) else {
            panic!("a repeated stamp was not named")
        };
        assert!(why.contains("depth's stamps stand still"), "{why}");
        assert_eq!(st.check("lidar", 10.1, at(0.1)), StampSays::Map);
        assert_eq!(st.check("depth", 9.99, at(0.2)), StampSays::Still(None));
        assert_eq!(st.check("lidar", 10.2, at(0.2)), StampSays::Map);
        assert_eq!(st.still, 2);
        assert_eq!(st.check("depth", 10.3, at(0.3)), StampSays::Map);
        assert_eq!(st.still, 2);
    }
}
