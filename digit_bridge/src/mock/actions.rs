//! The mock's action command as Agility's user manual (release 2021.06.01, "Action Commands")
//! describes it: an execution tree of atomic actions inside container actions, each node with
//! a status, the top-level status sent to the commanding client whenever it changes.
//!
//! The rules, each as the manual states it:
//! * `action-idle`: stand in place; `success` at once.
//! * `action-stand`: stand; `success` once it has adjusted its pose (its duration, 1 s).
//! * `action-move`: `running` while accelerating, `success` once it tracks the velocity (so
//!   `success` is not "done"), `failure` while an imminent collision is detected (the robot
//!   stands meanwhile).
//! * `action-goto`: `running`; `success` within its tolerances (back to `running` if the
//!   robot leaves them); `failure` while it has no clear way (it stands).
//! * `action-sequential`: runs its children in order, moving on when the current one
//!   succeeds; `success` when the last one does; `failure` while the current one fails.
//! * `action-timeout`: the child's status until the child has run `timeout`, then `failure`.
//!   The child goes on.
//! * `action-duration`: `running` until `duration` has passed (from the start, or from the
//!   child's first `success` with `after-success`), then `success`; `failure` whenever the
//!   child fails. The child goes on: only a sequence moving past it ends it.
//!
//! Statuses do not latch. The invariant the client's bound rests on: the leaf that moves the
//! robot is the one a sequence is at, so `[duration {move}, idle]` stands the robot once the
//! duration has passed, whatever the client does after.

use crate::protocol::{Pose2, Status};

#[derive(Debug, Clone)]
pub(super) enum Motion {
    Goto {
        target: Pose2,
        pos_tol: f64,
        ori_tol: f64,
        /// Digit's own avoidance: `Some(threshold)` when on.
        avoid: Option<f64>,
    },
    Move {
        vx: f64,
        vy: f64,
        wz: f64,
        avoid: Option<f64>,
    },
    Stand,
    Idle,
}

impl Motion {
    pub(super) fn kind(&self) -> &'static str {
        match self {
            Motion::Goto { .. } => "goto",
            Motion::Move { .. } => "move",
            Motion::Stand => "stand",
            Motion::Idle => "idle",
        }
    }
}

/// One node of the execution state.
#[derive(Debug, Clone)]
pub(super) enum Node {
    Leaf(Leaf),
    Sequential {
        children: Vec<Node>,
        /// The child executing; `children.len()` once the last one succeeded.
        index: usize,
    },
    Timeout {
        child: Box<Node>,
        seconds: f64,
        started: Option<f64>,
    },
    Duration {
        child: Box<Node>,
        seconds: f64,
        after_success: bool,
        started: Option<f64>,
        /// When the child first reported `success`.
        child_success: Option<f64>,
    },
}

/// An atomic action: what the robot does, since when, and the status it reports.
#[derive(Debug, Clone)]
pub(super) struct Leaf {
    pub(super) motion: Motion,
    pub(super) started: Option<f64>,
    pub(super) status: Status,
}

impl Node {
    pub(super) fn leaf(motion: Motion) -> Node {
        Node::Leaf(Leaf {
            motion,
            started: None,
            status: Status::Running,
        })
    }

    /// The leaf the robot performs at `t` (each node on the way marked started), or `None`
    /// where a sequence has finished (the robot idles).
    pub(super) fn executing(&mut self, t: f64) -> Option<&mut Leaf> {
        match self {
            Node::Leaf(l) => {
                l.started.get_or_insert(t);
                Some(l)
            }
            Node::Sequential { children, index } => children.get_mut(*index)?.executing(t),
            Node::Timeout { child, started, .. } | Node::Duration { child, started, .. } => {
                started.get_or_insert(t);
                child.executing(t)
            }
        }
    }

    /// The node's status at `t`, from its leaves' (set by the robot this tick); a sequence
    /// whose child succeeded moves on to the next (which starts at the next tick).
    pub(super) fn evaluate(&mut self, t: f64) -> Status {
        match self {
            Node::Leaf(l) => l.status,
            Node::Sequential { children, index } => {
                while let Some(c) = children.get_mut(*index) {
                    match c.evaluate(t) {
                        Status::Success => *index += 1,
                        other => return other,
                    }
                    // The next child starts executing at the next tick.
                    if children.get(*index).is_some() {
                        return Status::Running;
                    }
                }
                Status::Success
            }
            Node::Timeout {
                child,
                seconds,
                started,
            } => {
                let s = child.evaluate(t);
                if started.is_some_and(|s0| t - s0 > *seconds) {
                    Status::Failure
                } else {
                    s
                }
            }
            Node::Duration {
                child,
                seconds,
                after_success,
                started,
                child_success,
            } => {
                let s = child.evaluate(t);
                if s == Status::Success {
                    child_success.get_or_insert(t);
                }
                if s == Status::Failure {
                    return Status::Failure;
                }
                let from = if *after_success {
                    *child_success
                } else {
                    *started
                };
                if from.is_some_and(|f| t - f >= *seconds - 1e-9) {
                    Status::Success
                } else {
                    Status::Running
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mv() -> Motion {
        Motion::Move {
            vx: 0.3,
            vy: 0.0,
            wz: 0.0,
            avoid: None,
        }
    }

    /// Runs `node` from 0 to `until` s in 10 ms ticks, the executing leaf reporting `leaf_says`
    /// (by its motion and start); returns (t, top status, executing motion's kind) at each tick.
    fn run(
        node: &mut Node,
        until: f64,
        leaf_says: impl Fn(&Leaf, f64) -> Status,
    ) -> Vec<(f64, Status, &'static str)> {
        let mut out = Vec::new();
        for k in 0..=(until / 0.01).round() as usize {
            let t = k as f64 * 0.01;
            let kind = match node.executing(t) {
                Some(l) => {
                    l.status = leaf_says(l, t);
                    l.motion.kind()
                }
                None => "idle",
            };
            out.push((t, node.evaluate(t), kind));
        }
        out
    }

    /// What a leaf reports in these tests: a move tracks at once, idle succeeds at once.
    fn simple(l: &Leaf, _t: f64) -> Status {
        match l.motion {
            Motion::Idle => Status::Success,
            _ => Status::Running,
        }
    }

    fn bounded(seconds: f64) -> Node {
        Node::Sequential {
            children: vec![
                Node::Duration {
                    child: Box::new(Node::leaf(mv())),
                    seconds,
                    after_success: false,
                    started: None,
                    child_success: None,
                },
                Node::leaf(Motion::Idle),
            ],
            index: 0,
        }
    }

    #[test]
    fn a_bounded_move_idles_once_its_duration_has_passed() {
        let mut n = bounded(0.3);
        let ticks = run(&mut n, 1.0, simple);
        let moving: Vec<_> = ticks.iter().filter(|t| t.2 == "move").collect();
        let last_move = moving.last().unwrap().0;
        assert!((last_move - 0.3).abs() < 0.011, "moved until {last_move}");
        assert!(ticks.iter().filter(|t| t.0 > 0.32).all(|t| t.2 == "idle"));
        // The sequence succeeds once it reached idle: the bound fired.
        let first_success = ticks.iter().find(|t| t.1 == Status::Success).unwrap().0;
        assert!(
            first_success > 0.29 && first_success < 0.33,
            "{first_success}"
        );
        assert!(
            ticks
                .iter()
                .filter(|t| t.0 < 0.29)
                .all(|t| t.1 == Status::Running)
        );
    }

    #[test]
    fn a_duration_alone_is_a_status_wrapper_and_its_child_goes_on() {
        let mut n = Node::Duration {
            child: Box::new(Node::leaf(mv())),
            seconds: 0.3,
            after_success: false,
            started: None,
            child_success: None,
        };
        let ticks = run(&mut n, 1.0, simple);
        assert!(ticks.iter().all(|t| t.2 == "move"), "the move never stops");
        assert!(
            ticks
                .iter()
                .filter(|t| t.0 >= 0.3)
                .all(|t| t.1 == Status::Success)
        );
    }

    #[test]
    fn after_success_counts_from_the_childs_first_success() {
        let mut n = Node::Duration {
            child: Box::new(Node::leaf(mv())),
            seconds: 0.2,
            after_success: true,
            started: None,
            child_success: None,
        };
        // The move tracks its velocity from 0.5 s on.
        let ticks = run(&mut n, 1.0, |_, t| {
            if t >= 0.5 {
                Status::Success
            } else {
                Status::Running
            }
        });
        let first = ticks.iter().find(|t| t.1 == Status::Success).unwrap().0;
        assert!((first - 0.7).abs() < 0.011, "{first}");
    }

    #[test]
    fn a_failing_child_fails_its_containers_and_statuses_do_not_latch() {
        let mut n = bounded(5.0);
        let ticks = run(&mut n, 1.0, |_, t| {
            if (0.2..0.4).contains(&t) {
                Status::Failure
            } else {
                Status::Running
            }
        });
        for (t, s, _) in &ticks {
            let want = if (0.2..0.4).contains(t) {
                Status::Failure
            } else {
                Status::Running
            };
            assert_eq!(*s, want, "at {t}");
        }
    }

    #[test]
    fn a_timeout_fails_after_its_time_and_its_child_goes_on() {
        let mut n = Node::Timeout {
            child: Box::new(Node::leaf(mv())),
            seconds: 0.5,
            started: None,
        };
        let ticks = run(&mut n, 1.0, simple);
        assert!(ticks.iter().all(|t| t.2 == "move"));
        for (t, s, _) in &ticks {
            let want = if *t > 0.5 + 1e-9 {
                Status::Failure
            } else {
                Status::Running
            };
            assert_eq!(*s, want, "at {t}");
        }
    }

    #[test]
    fn an_empty_sequence_succeeds_at_once() {
        let mut n = Node::Sequential {
            children: vec![],
            index: 0,
        };
        assert!(n.executing(0.0).is_none());
        assert_eq!(n.evaluate(0.0), Status::Success);
    }
}
