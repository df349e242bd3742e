//! The mock's answer to each request a client sends, one function per request kind: what the
//! robot does, and the typed [`Event`]s it sends back. Everything the documentation does not
//! allow is refused with an `error` (the mock honours or refuses, never ignores).

use serde_json::{Value, json};

use super::actions::{Motion, Node};
use super::refusal::Refusal;
use super::robot::{Current, Holder, Query, Robot};
use super::sensors::{AGILITY_IMAGE_STREAMS, PendingStart};
use crate::protocol::{
    Action, CHANGE_ACTION, Event, FlowControl, Frame, KinematicsQuery, Request, Status,
};

/// One text frame from connection `conn`: parsed, checked and answered.
pub(super) fn handle(r: &mut Robot, conn: u64, text: &str) {
    let f = match Frame::parse(text) {
        Ok(f) => f,
        Err(e) => {
            let refnum = serde_json::from_str::<Value>(text)
                .ok()
                .and_then(|v| v.get(2).and_then(Value::as_u64));
            let info = format!("malformed message: {e}");
            return r.send(conn, &Event::Error { info }, refnum);
        }
    };
    let mut ctx = Ctx {
        r,
        conn,
        refnum: f.refnum,
    };
    let req = match Request::parse(&f) {
        Ok(q) => q,
        Err(e) => return ctx.error(Refusal::from(e).to_string()),
    };
    let answer = match req {
        Request::RequestPrivilege {
            privilege,
            priority,
        } => request_privilege(&mut ctx, &privilege, priority),
        Request::DropPrivilege => drop_privilege(&mut ctx),
        Request::GetPrivileges => Ok(ctx.privileges(ctx.holds())),
        Request::GetObjectKinematics(q) => get_object_kinematics(&mut ctx, &q),
        Request::GetRobotStatus => Ok(robot_status(&ctx)),
        Request::QueryGroup { queries, period_s } => query_group(&mut ctx, queries, period_s),
        Request::CancelQuery { reference } => cancel_query(&mut ctx, reference),
        Request::RemoveAction { reference } => remove_action(&mut ctx, reference),
        Request::Action(action) => start_action(&mut ctx, &action),
        Request::GetPerceptionStreams => Ok(Some(perception_streams(&ctx))),
        Request::PerceptionStreamStart {
            stream,
            flow_control,
        } => perception_stream_start(&mut ctx, &stream, flow_control),
        Request::PerceptionStreamStop { stream } => perception_stream_stop(&mut ctx, &stream),
    };
    match answer {
        Ok(Some(e)) => ctx.reply(&e),
        Ok(None) => {}
        Err(refusal) => ctx.error(refusal.to_string()),
    }
}

/// The streams the robot's sensors offer (the scene's point streams and Agility's image
/// streams, listed but not served), and those running.
fn perception_streams(ctx: &Ctx<'_>) -> Event {
    let mut available: Vec<String> = ctx
        .r
        .cfg
        .sensors
        .as_ref()
        .map(|s| s.streams().into_iter().map(|s| s.name).collect())
        .unwrap_or_default();
    if !available.is_empty() {
        available.extend(AGILITY_IMAGE_STREAMS.iter().map(|s| s.to_string()));
    }
    Event::PerceptionStreams {
        available,
        active: ctx.r.streams.iter().cloned().collect(),
    }
}

/// Takes a start: the server binds its port and answers with it.
fn perception_stream_start(ctx: &mut Ctx<'_>, name: &str, flow: FlowControl) -> Answer {
    let streams = ctx
        .r
        .cfg
        .sensors
        .as_ref()
        .map(|s| s.streams())
        .unwrap_or_default();
    if !streams.is_empty() && AGILITY_IMAGE_STREAMS.contains(&name) {
        return Err(Refusal::ImageStream(name.to_string()));
    }
    let Some(spec) = streams.iter().find(|s| s.name == name) else {
        let names: Vec<&str> = streams.iter().map(|s| s.name.as_str()).collect();
        let list = if names.is_empty() {
            "none: the mock was started without --scene".to_string()
        } else {
            names.join(", ")
        };
        return Err(Refusal::NoStream(name.to_string(), list));
    };
    if !ctx.r.streams.insert(name.to_string()) {
        return Err(Refusal::DuplicateStream(name.to_string()));
    }
    ctx.r.stream_starts.push(PendingStart {
        conn: ctx.conn,
        refnum: ctx.refnum,
        spec: spec.clone(),
        flow,
    });
    Ok(None)
}

/// Stops a stream (its port closes after the frame in flight). The robot's answer to a stop
/// is not documented; the mock sends none.
fn perception_stream_stop(ctx: &mut Ctx<'_>, name: &str) -> Answer {
    ctx.r.streams.remove(name);
    Ok(None)
}

/// A reply, none (the request answers later or not at all), or the `error` it gets.
type Answer = Result<Option<Event>, Refusal>;

/// The request being answered: the robot, the connection and the request's refnum.
struct Ctx<'a> {
    r: &'a mut Robot,
    conn: u64,
    refnum: Option<u64>,
}

impl Ctx<'_> {
    /// The reply, and beside it a warning when the `warn` fault is on.
    fn reply(&self, e: &Event) {
        self.r.send(self.conn, e, self.refnum);
        if self.r.cfg.faults.warn {
            let w = Event::Warning {
                info: "injected warning".into(),
            };
            self.r.send(self.conn, &w, self.refnum);
        }
    }

    fn error(&self, info: String) {
        self.r.send(self.conn, &Event::Error { info }, self.refnum);
    }

    fn holds(&self) -> bool {
        self.r.holder.is_some_and(|h| h.conn == self.conn)
    }

    fn privileges(&self, has: bool) -> Option<Event> {
        Some(Event::Privileges { has })
    }
}

/// One holder at a time; a higher or equal priority takes the privilege (the victim's action
/// turns `inactive`).
fn request_privilege(c: &mut Ctx<'_>, privilege: &str, priority: i64) -> Answer {
    if privilege != CHANGE_ACTION {
        return Err(Refusal::UnknownPrivilege(privilege.to_string()));
    }
    let granted = match c.r.holder {
        None => true,
        Some(h) if h.conn == c.conn => true,
        Some(h) => priority >= h.priority,
    };
    if granted {
        // The manual: when a client loses or obtains the privilege, the action command is
        // reset to action-idle.
        if c.r.holder.is_none_or(|h| h.conn != c.conn) {
            c.r.cancel("privilege taken by another client");
        }
        c.r.holder = Some(Holder {
            conn: c.conn,
            priority,
            since: c.r.t,
        });
    }
    Ok(c.privileges(granted))
}

fn drop_privilege(c: &mut Ctx<'_>) -> Answer {
    if c.holds() {
        c.r.holder = None;
        c.r.cancel("privilege dropped");
    }
    Ok(c.privileges(false))
}

fn get_object_kinematics(c: &mut Ctx<'_>, q: &KinematicsQuery) -> Answer {
    check_kinematics_request(q)?;
    c.r.kinematics(&q.representation).map(Some)
}

fn robot_status(c: &Ctx<'_>) -> Option<Event> {
    Some(Event::RobotStatus {
        operation_mode: Some(c.r.operation_mode().to_string()),
        status: Some("ok".into()),
    })
}

/// A periodic query: its results come as `query-group` frames under the request's refnum.
fn query_group(c: &mut Ctx<'_>, queries: Vec<KinematicsQuery>, period_s: f64) -> Answer {
    if let Some(e) = queries
        .iter()
        .find_map(|q| check_kinematics_request(q).err())
    {
        return Err(e);
    }
    let refnum = c.refnum.ok_or(Refusal::NoRefnum)?;
    let t = c.r.t;
    c.r.queries.push(Query {
        conn: c.conn,
        refnum,
        queries,
        period: period_s,
        next: t,
    });
    Ok(None)
}

fn cancel_query(c: &mut Ctx<'_>, reference: u64) -> Answer {
    let conn = c.conn;
    c.r.queries
        .retain(|q| !(q.conn == conn && q.refnum == reference));
    Ok(None)
}

/// Removes the action named by its refnum (the top-level one: the mock keeps no refnums of
/// nested actions) or, with none, the top-level action: either way the robot idles. A refnum
/// not in the action command is an `error`, as the manual says.
fn remove_action(c: &mut Ctx<'_>, reference: Option<u64>) -> Answer {
    if !c.holds() {
        return Err(Refusal::NoPrivilege("remove-action"));
    }
    let top = c.r.action.as_ref().and_then(|a| a.refnum);
    match reference {
        Some(r) if top != Some(r) => Err(Refusal::NoSuchAction(r)),
        _ => {
            c.r.cancel("removed");
            Ok(None)
        }
    }
}

/// A new action replaces the current one (which turns `inactive`); it needs the privilege
/// and the `locomotion` mode.
fn start_action(c: &mut Ctx<'_>, action: &Action) -> Answer {
    let kind = action.kind();
    if !c.holds() {
        return Err(Refusal::NoPrivilege(kind));
    }
    if c.r.operation_mode() != "locomotion" {
        let mode = c.r.operation_mode().to_string();
        return Err(Refusal::Mode { kind, mode });
    }
    let node = node_of(action, c.r.cfg.faults.refuse_mobility)?;
    if c.r.commanded.len() >= super::robot::COMMANDED_KEPT {
        c.r.commanded.pop_front();
    }
    let t = c.r.t;
    c.r.commanded.push_back((t, kind));
    if c.r.action.is_some() {
        c.r.cancel("replaced");
    }
    c.r.action = Some(Current {
        conn: c.conn,
        refnum: c.refnum,
        node,
        status: Status::Inactive,
    });
    // The first status goes out at once (the manual: "when the action is first commanded").
    let t = c.r.t;
    c.r.execute(t);
    Ok(None)
}

/// The execution tree of an action; refused fields are errors (the mock honours or refuses,
/// never ignores).
pub(super) fn node_of(a: &Action, refuse_mobility: bool) -> Result<Node, Refusal> {
    let avoidance = |m: Option<&Value>| avoidance(m, refuse_mobility);
    Ok(match a {
        Action::Goto {
            target,
            reference_frame,
            position_tolerance,
            orientation_tolerance,
            mobility,
        } => {
            if let Some(fr) = reference_frame
                && *fr != json!({"special-frame": "world"})
            {
                return Err(Refusal::ReferenceFrame(fr.clone()));
            }
            Node::leaf(Motion::Goto {
                target: *target,
                // The manual's defaults.
                pos_tol: position_tolerance.unwrap_or(0.2),
                ori_tol: orientation_tolerance.unwrap_or(0.2),
                avoid: avoidance(mobility.as_ref())?,
            })
        }
        Action::Move { axy, mobility } => Node::leaf(Motion::Move {
            wz: axy[0],
            vx: axy[1],
            vy: axy[2],
            avoid: avoidance(mobility.as_ref())?,
        }),
        Action::Stand => Node::leaf(Motion::Stand),
        Action::Idle => Node::leaf(Motion::Idle),
        Action::Sequential(list) => Node::Sequential {
            children: list
                .iter()
                .map(|a| node_of(a, refuse_mobility))
                .collect::<Result<_, _>>()?,
            index: 0,
        },
        Action::Timeout { action, seconds } => Node::Timeout {
            child: Box::new(node_of(action, refuse_mobility)?),
            seconds: *seconds,
            started: None,
        },
        Action::Duration {
            action,
            seconds,
            after_success,
        } => Node::Duration {
            child: Box::new(node_of(action, refuse_mobility)?),
            seconds: *seconds,
            after_success: *after_success,
            started: None,
            child_success: None,
        },
    })
}

/// The obstacle threshold the robot's own avoidance keeps when no `obstacle-threshold` is
/// given (the robot's default is not documented; the mock's).
pub(super) const DEFAULT_OBSTACLE_THRESHOLD_M: f64 = 0.1;

/// `mobility-parameters`: honoured or refused, never ignored. `avoid-obstacles` (default on)
/// and `obstacle-threshold` (>= 0) are what the mock models; the manual's other keys
/// (`velocity-max`, `leg-length`, ...) are refused as not modelled. Returns the threshold
/// kept when avoidance is on, `None` when it is off. With `refuse_all` (the
/// `refuse-mobility` fault) every key is refused.
fn avoidance(m: Option<&Value>, refuse_all: bool) -> Result<Option<f64>, Refusal> {
    let (mut on, mut threshold) = (true, DEFAULT_OBSTACLE_THRESHOLD_M);
    match m {
        None | Some(Value::Null) => {}
        Some(Value::Object(m)) => {
            for (k, v) in m {
                if refuse_all {
                    return Err(Refusal::UnknownMobilityKey(k.clone()));
                }
                match (k.as_str(), v) {
                    ("avoid-obstacles", Value::Bool(b)) => on = *b,
                    ("obstacle-threshold", v) => {
                        threshold = v
                            .as_f64()
                            .filter(|t| *t >= 0.0 && t.is_finite())
                            .ok_or_else(|| Refusal::MobilityValue(k.clone(), v.clone()))?;
                    }
                    ("avoid-obstacles", v) => {
                        return Err(Refusal::MobilityValue(k.clone(), v.clone()));
                    }
                    (other, _) => {
                        return Err(Refusal::MobilityKey(other.to_string()));
                    }
                }
            }
        }
        Some(other) => return Err(Refusal::MobilityShape(other.clone())),
    }
    Ok(on.then_some(threshold))
}

/// A kinematics request the mock can answer: the base, relative to the world.
fn check_kinematics_request(q: &KinematicsQuery) -> Result<(), Refusal> {
    if q.object != json!({"robot-frame": "base"}) {
        return Err(Refusal::Object(q.object.clone()));
    }
    if q.relative_to != json!({"special-frame": "world"}) {
        return Err(Refusal::RelativeTo(q.relative_to.clone()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::MockConfig;
    use crate::mock::robot::Conn;
    use tokio::sync::mpsc::{UnboundedReceiver, unbounded_channel};
    use tokio_tungstenite::tungstenite::Message;

    /// A robot with connections 1 and 2, and what each receives.
    fn robot(cfg: MockConfig) -> (Robot, [UnboundedReceiver<Message>; 2]) {
        let mut r = Robot::new(cfg);
        let mut rx = Vec::new();
        for id in [1, 2] {
            let (tx, r2) = unbounded_channel();
            r.conns.insert(
                id,
                Conn {
                    tx,
                    frozen: Default::default(),
                },
            );
            rx.push(r2);
        }
        let [a, b] = <[_; 2]>::try_from(rx).ok().unwrap();
        (r, [a, b])
    }

    /// What `conn` has received since the last look, as frames.
    fn received(rx: &mut UnboundedReceiver<Message>) -> Vec<Frame> {
        let mut out = Vec::new();
        while let Ok(Message::Text(t)) = rx.try_recv() {
            out.push(Frame::parse(&t).unwrap());
        }
        out
    }

    fn events(rx: &mut UnboundedReceiver<Message>) -> Vec<(Event, Option<u64>)> {
        received(rx)
            .iter()
            .map(|f| (Event::read(f), f.refnum))
            .collect()
    }

    fn error(rx: &mut UnboundedReceiver<Message>) -> String {
        match events(rx).as_slice() {
            [(Event::Error { info }, _)] => info.clone(),
            other => panic!("wanted one error, got {other:?}"),
        }
    }

    const PRIV: &str =
        r#"["request-privilege",{"privilege":"change-action-command","priority":0},1]"#;

    #[test]
    fn malformed_and_unknown_messages_get_an_error_under_their_refnum() {
        let (mut r, [mut a, _]) = robot(MockConfig::default());
        handle(&mut r, 1, r#"["x", 3, 7]"#);
        assert!(
            matches!(events(&mut a).as_slice(), [(Event::Error { info }, Some(7))] if info.contains("malformed"))
        );
        handle(&mut r, 1, r#"["teleport",{},8]"#);
        assert!(error(&mut a).contains("unknown message type `teleport`"));
        handle(&mut r, 1, "not json");
        assert!(error(&mut a).contains("malformed"));
    }

    #[test]
    fn motion_needs_the_privilege_and_a_higher_priority_steals_it() {
        let (mut r, [mut a, mut b]) = robot(MockConfig::default());
        handle(&mut r, 1, r#"["action-stand",{},2]"#);
        assert!(error(&mut a).contains("needs the change-action-command privilege"));
        handle(&mut r, 1, PRIV);
        assert_eq!(events(&mut a), [(Event::Privileges { has: true }, Some(1))]);
        handle(
            &mut r,
            1,
            r#"["action-move",{"velocity":{"axy":[0,0.3,0]}},3]"#,
        );
        // A perfect robot tracks the velocity at once: `success` (not "done").
        assert_eq!(
            events(&mut a),
            [(
                Event::ActionStatus {
                    status: Status::Success,
                    info: String::new()
                },
                Some(3)
            )]
        );
        // A lower priority is refused; an equal one takes it, and the victim's action ends.
        handle(
            &mut r,
            2,
            r#"["request-privilege",{"privilege":"change-action-command","priority":-1},1]"#,
        );
        assert_eq!(
            events(&mut b),
            [(Event::Privileges { has: false }, Some(1))]
        );
        handle(&mut r, 2, PRIV);
        assert_eq!(events(&mut b), [(Event::Privileges { has: true }, Some(1))]);
        assert!(matches!(
            events(&mut a).as_slice(),
            [(Event::ActionStatus { status: Status::Inactive, info }, Some(3))] if info.contains("taken")
        ));
        assert!(r.action.is_none());
        handle(&mut r, 1, r#"["get-privileges",{},4]"#);
        assert_eq!(
            events(&mut a),
            [(Event::Privileges { has: false }, Some(4))]
        );
    }

    #[test]
    fn remove_action_as_the_manual_says_and_query_group_needs_one() {
        let (mut r, [mut a, _]) = robot(MockConfig::default());
        handle(&mut r, 1, PRIV);
        handle(&mut r, 1, r#"["action-stand",{},5]"#);
        received(&mut a);
        // A refnum not in the action command: an error, and the action stays.
        handle(&mut r, 1, r#"["remove-action",{"reference-number":6},7]"#);
        assert!(error(&mut a).contains("no action with reference-number 6"));
        assert!(r.action.is_some(), "another refnum: kept");
        handle(&mut r, 1, r#"["remove-action",{"reference-number":5},8]"#);
        assert!(r.action.is_none(), "removed: the robot idles");
        received(&mut a);
        // Without a refnum, the top-level action is replaced with idle.
        handle(&mut r, 1, r#"["action-stand",{},11]"#);
        handle(&mut r, 1, r#"["remove-action",{},12]"#);
        assert!(r.action.is_none(), "no refnum: the robot idles");
        assert!(matches!(
            events(&mut a).last(),
            Some((
                Event::ActionStatus {
                    status: Status::Inactive,
                    ..
                },
                Some(11)
            ))
        ));
        handle(
            &mut r,
            1,
            r#"["query-group",{"queries":[["get-object-kinematics",{}]],"period":0.1}]"#,
        );
        assert!(error(&mut a).contains("needs a refnum"));
        handle(
            &mut r,
            1,
            r#"["query-group",{"queries":[["get-object-kinematics",{}]],"period":0.1},9]"#,
        );
        assert_eq!(r.queries.len(), 1);
        handle(&mut r, 1, r#"["cancel-query",{"reference-number":9},10]"#);
        assert!(r.queries.is_empty());
    }

    #[test]
    fn kinematics_in_the_representation_asked_for_or_refused() {
        let cfg = MockConfig {
            pose: crate::protocol::Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: 0.5,
            },
            ..Default::default()
        };
        let (mut r, [mut a, _]) = robot(cfg);
        for rep in ["rpyxyz", "rpyxy", "axy", "xy"] {
            handle(
                &mut r,
                1,
                &format!(r#"["get-object-kinematics",{{"representation":"{rep}"}},3]"#),
            );
            let f = received(&mut a);
            assert_eq!(f.len(), 1);
            assert!(f[0].get("transform").unwrap().get(rep).is_some(), "{rep}");
            let (p, _) = Event::read(&f[0]).base_pose().unwrap();
            assert_eq!((p.x, p.y), (1.0, 2.0), "{rep}");
        }
        handle(
            &mut r,
            1,
            r#"["get-object-kinematics",{"representation":"qxyz"},3]"#,
        );
        assert!(error(&mut a).contains("not supported by the mock"));
        handle(
            &mut r,
            1,
            r#"["get-object-kinematics",{"object":{"robot-frame":"left-foot"}},3]"#,
        );
        assert!(error(&mut a).contains("only {\"robot-frame\": \"base\"}"));
    }

    #[test]
    fn refused_fields_modes_and_the_warning_fault() {
        let mut cfg = MockConfig::default();
        cfg.faults.warn = true;
        let (mut r, [mut a, _]) = robot(cfg);
        handle(&mut r, 1, PRIV);
        assert!(matches!(
            events(&mut a).as_slice(),
            [
                (Event::Privileges { has: true }, Some(1)),
                (Event::Warning { .. }, Some(1))
            ]
        ));
        // Digit's own avoidance is honoured (on, with its threshold), never ignored: what
        // the mock cannot take is refused by name.
        for (mobility, named) in [
            (r#"{"avoid-obstacles":"yes"}"#, "avoid-obstacles"),
            (r#"{"obstacle-threshold":-1}"#, "obstacle-threshold"),
            (r#"{"velocity-max":[1,1,1]}"#, "velocity-max"),
            ("3", "must be an object"),
        ] {
            handle(
                &mut r,
                1,
                &format!(
                    r#"["action-goto",{{"target":{{"xy":[1,1]}},"mobility-parameters":{mobility}}},2]"#
                ),
            );
            let e = error(&mut a);
            assert!(e.contains(named), "{mobility}: {e}");
        }
        handle(
            &mut r,
            1,
            r#"["action-goto",{"target":{"xy":[1,1]},"mobility-parameters":{"avoid-obstacles":true,"obstacle-threshold":0.1}},2]"#,
        );
        assert!(matches!(
            events(&mut a).as_slice(),
            [(Event::ActionStatus { .. }, Some(2)), ..]
        ));
        handle(
            &mut r,
            1,
            r#"["action-goto",{"target":{"xy":[1,1]},"reference-frame":{"robot-frame":"base"}},2]"#,
        );
        assert!(error(&mut a).contains("reference-frame"));
        let mut cfg = MockConfig::default();
        cfg.faults.mode = Some("sitting".into());
        let (mut r, [mut a, _]) = robot(cfg);
        handle(&mut r, 1, PRIV);
        handle(&mut r, 1, r#"["get-robot-status",{},2]"#);
        received(&mut a);
        handle(&mut r, 1, r#"["action-stand",{},3]"#);
        assert!(error(&mut a).contains("operation mode is `sitting`"));
    }
}
