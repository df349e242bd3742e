//! People: upright cylinders that appear, walk a path of waypoints at their speeds, stand
//! where the scene says, stop for the robot as a person would, and leave at the path's end.

use serde::Deserialize;

use crate::geom::P2;

/// A person stops while the robot's disc is within this of theirs (m), ahead of them.
pub const STOP_AHEAD_M: f64 = 0.3;

/// A person in a scene (`[[people]]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Person {
    /// Where they walk, metres in the scene's frame: they appear at the first waypoint.
    pub path: Vec<P2>,
    /// Walking speed (m/s): one for every leg, or one per leg.
    #[serde(default = "default_speed")]
    pub speed: Speed,
    /// How long they stand at each waypoint (s): one per waypoint, or none (they stand
    /// nowhere).
    #[serde(default)]
    pub stand_s: Vec<f64>,
    #[serde(default = "default_radius")]
    pub radius: f64,
    #[serde(default = "default_height")]
    pub height: f64,
    /// Appears this many seconds after the mock starts...
    #[serde(default)]
    pub appear_at_s: Option<f64>,
    /// ...or once the robot's base is within this distance of the first waypoint.
    #[serde(default)]
    pub appear_within_m: Option<f64>,
    /// At the path's end they stay, standing at the last waypoint, instead of leaving.
    #[serde(default)]
    pub stays: bool,
}

/// A person's walking speed: one for the whole path or one per leg.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum Speed {
    All(f64),
    Legs(Vec<f64>),
}

fn default_speed() -> Speed {
    Speed::All(1.0)
}
fn default_radius() -> f64 {
    0.25
}
fn default_height() -> f64 {
    1.7
}

/// Where a person is: their centre, and where they walk (a unit vector; `None` while they
/// stand).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Place {
    pub center: P2,
    pub heading: Option<P2>,
}

impl Person {
    /// The speed on leg `k` (from waypoint `k` to `k + 1`).
    pub fn leg_speed(&self, k: usize) -> f64 {
        match &self.speed {
            Speed::All(v) => *v,
            Speed::Legs(v) => v[k],
        }
    }

    /// Where they are `own_s` seconds of their own time after they appeared (the time they
    /// stood for the robot not counted), `None` once they left.
    pub fn place(&self, own_s: f64) -> Option<Place> {
        let n = self.path.len();
        let mut t = own_s.max(0.0);
        for k in 0..n {
            let stand = self.stand_s.get(k).copied().unwrap_or(0.0);
            if t < stand {
                return Some(Place {
                    center: self.path[k],
                    heading: None,
                });
            }
            t -= stand;
            if k + 1 == n {
                break;
            }
            let (a, b) = (self.path[k], self.path[k + 1]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let dur = len / self.leg_speed(k);
            if t < dur {
                let f = t / dur;
                return Some(Place {
                    center: [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])],
                    heading: Some([(b[0] - a[0]) / len, (b[1] - a[1]) / len]),
                });
            }
            t -= dur;
        }
        self.stays.then(|| Place {
            center: self.path[n - 1],
            heading: None,
        })
    }

    /// Whether they stop at `place` for a robot whose disc (`robot_radius_m`) stands at
    /// `robot`: while they walk, with the robot's disc within `STOP_AHEAD_M` of theirs and
    /// ahead of them (in the half-plane they walk into).
    pub fn stops_for(&self, place: &Place, robot: P2, robot_radius_m: f64) -> bool {
        let Some(h) = place.heading else {
            return false;
        };
        let d = [robot[0] - place.center[0], robot[1] - place.center[1]];
        let gap = d[0].hypot(d[1]) - self.radius - robot_radius_m;
        gap <= STOP_AHEAD_M && d[0] * h[0] + d[1] * h[1] > 0.0
    }
}

/// A person's walk through the mock's time: when they appeared, how far their own clock has
/// run, and when it was last stepped.
#[derive(Debug, Clone, Copy, Default)]
pub struct Walker {
    pub appeared: Option<f64>,
    own_s: f64,
    at_s: f64,
}

impl Walker {
    /// Steps `p`'s walk to the mock's time `t_s` with the robot at `robot`: they appear at
    /// their time or once the robot is near, and their clock runs but while they stop for
    /// the robot (`Person::stops_for`). Where they are now, `None` before they appear and
    /// after they left. Time never runs back: an earlier `t_s` reads them where they are.
    pub fn step(&mut self, p: &Person, t_s: f64, robot: P2, robot_radius_m: f64) -> Option<Place> {
        if self.appeared.is_none() {
            let near = p
                .appear_within_m
                .is_some_and(|r| (robot[0] - p.path[0][0]).hypot(robot[1] - p.path[0][1]) <= r);
            if !(p.appear_at_s.is_some_and(|a| t_s >= a) || near) {
                return None;
            }
            self.appeared = Some(t_s);
            self.at_s = t_s;
        }
        if t_s > self.at_s {
            let now = p.place(self.own_s);
            if !now.is_some_and(|pl| p.stops_for(&pl, robot, robot_radius_m)) {
                self.own_s += t_s - self.at_s;
            }
            self.at_s = t_s;
        }
        p.place(self.own_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(text: &str) -> Person {
        toml::from_str(text).unwrap()
    }

    /// A person stands at each waypoint as long as told, walks each leg at its speed, and
    /// leaves at the end (or stays).
    #[test]
    fn a_person_walks_their_path_stands_where_told_and_leaves() {
        let p = person(
            "path = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]\nspeed = [1.0, 0.5]\nstand_s = [1.0, 3.0, 0.0]\nappear_at_s = 0.0",
        );
        assert_eq!(p.place(0.5).unwrap().center, [0.0, 0.0]);
        assert_eq!(p.place(0.5).unwrap().heading, None);
        let walking = p.place(2.0).unwrap();
        assert_eq!(walking.center, [1.0, 0.0]);
        assert_eq!(walking.heading, Some([1.0, 0.0]));
        assert_eq!(p.place(4.0).unwrap().center, [2.0, 0.0]);
        let up = p.place(7.0).unwrap();
        assert!((up.center[1] - 0.5).abs() < 1e-12, "{up:?}");
        assert_eq!(p.place(8.01), None);
        let stays = Person { stays: true, ..p };
        assert_eq!(stays.place(100.0).unwrap().center, [2.0, 1.0]);
    }

    /// They stop while the robot is within 0.3 m ahead of them, not beside or behind, and
    /// walk on once it has gone; before they appear they are nowhere.
    #[test]
    fn a_person_stops_for_the_robot_ahead_and_walks_on() {
        let p = person("path = [[0.0, 0.0], [10.0, 0.0]]\nspeed = 1.0\nappear_within_m = 3.0");
        let mut w = Walker::default();
        assert_eq!(w.step(&p, 0.0, [5.0, 0.0], 0.25), None);
        assert_eq!(w.step(&p, 1.0, [2.0, 5.0], 0.25), None);
        assert!(w.step(&p, 2.0, [2.0, 1.0], 0.25).is_some());
        // The robot 1.5 m ahead: they walk on for a second, then stand 0.2 m short of it.
        let robot = [3.0, 0.0];
        let mut at = 0.0;
        for k in 1..=40 {
            at = w
                .step(&p, 2.0 + 0.1 * k as f64, robot, 0.25)
                .unwrap()
                .center[0];
        }
        let gap = robot[0] - at - 0.5;
        assert!(gap <= STOP_AHEAD_M && gap > STOP_AHEAD_M - 0.11, "{gap}");
        // Beside them (1 m off their line) or behind, the robot stops no one.
        let beside = Place {
            center: [1.0, 0.0],
            heading: Some([1.0, 0.0]),
        };
        assert!(!p.stops_for(&beside, [1.2, 1.0], 0.25));
        assert!(!p.stops_for(&beside, [0.6, 0.0], 0.25));
        assert!(p.stops_for(&beside, [1.6, 0.1], 0.25));
        // The robot gone, they walk on and leave.
        let on = w.step(&p, 11.0, [3.0, 5.0], 0.25).unwrap();
        assert!(on.center[0] > at + 4.9, "{on:?}");
        assert_eq!(w.step(&p, 20.0, [3.0, 5.0], 0.25), None);
        assert_eq!(
            w.step(&p, 6.0, [3.0, 5.0], 0.25),
            None,
            "time never runs back"
        );
    }

    /// A scene's people are checked where they enter: each bad value named by its key.
    #[test]
    fn bad_people_are_refused_by_key() {
        let scenes = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/scenes");
        let tmp = tempfile::tempdir().unwrap();
        let read = |people: &str| {
            let p = tmp.path().join("people.toml");
            let text = format!(
                "extends = {:?}\n[[people]]\n{people}\n",
                scenes.join("lab_room.toml")
            );
            std::fs::write(&p, text).unwrap();
            super::super::Scene::read(&p)
        };
        let ok = read("path = [[1.0, 1.0], [2.0, 1.0]]\nappear_at_s = 1.0").unwrap();
        assert_eq!(ok.people.len(), 1);
        for (people, key) in [
            ("path = []\nappear_at_s = 1.0", "people[0].path"),
            ("path = [[1.0, nan]]\nappear_at_s = 1.0", "people[0].path"),
            (
                "path = [[1.0, 1.0]]\nradius = 0.0\nappear_at_s = 1.0",
                "people[0].radius",
            ),
            (
                "path = [[1.0, 1.0], [2.0, 1.0]]\nspeed = -1.0\nappear_at_s = 1.0",
                "people[0].speed",
            ),
            (
                "path = [[1.0, 1.0], [2.0, 1.0]]\nspeed = [1.0, 2.0]\nappear_at_s = 1.0",
                "people[0].speed",
            ),
            (
                "path = [[1.0, 1.0], [2.0, 1.0]]\nstand_s = [1.0]\nappear_at_s = 1.0",
                "people[0].stand_s",
            ),
            (
                "path = [[1.0, 1.0]]\nstand_s = [-1.0]\nappear_at_s = 1.0",
                "people[0].stand_s",
            ),
            (
                "path = [[1.0, 1.0]]\nappear_within_m = inf",
                "people[0].appear_within_m",
            ),
            ("path = [[1.0, 1.0]]", "people[0]"),
        ] {
            let e = read(people).unwrap_err().to_string();
            assert!(e.contains(&format!("`{key}`")), "{people}: {e}");
        }
        let e = read("path = [[1.0, 1.0]]\nappear_at_s = 1.0\nwalks = true").unwrap_err();
        assert!(e.to_string().contains("unknown field `walks`"), "{e}");
    }
}
