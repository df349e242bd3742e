//! The faults the mock injects on demand, and their `--faults` spelling.

/// Faults to inject. Parsed from `--faults` as comma-separated items: `refuse`, `drop=S`
/// (close the commanding connection S seconds of simulated time after it was granted the
/// privilege; observers stay connected), `fail-goto=S` (every
/// goto reports `failure` for its first S seconds, then runs), `hunt-goto=S` (every goto
/// runs for its first S seconds without ending, the robot standing, as a goto hunting about a
/// target within its tolerance's width does), `steal=S` (another client takes
/// the privilege S seconds after it was granted), `warn` (a warning beside every reply),
/// `delay=MS` (replies wait MS real milliseconds), `disconnect=keep|stand` (what the robot does
/// when the commanding client goes away; default stand), `half-open=S` (S seconds after the
/// grant, the commanding connection stops reading and writing but stays open), `stall=S` (the
/// periodic pose results stop S seconds after the grant), `block=S:D` (from S seconds after the
/// grant, for D seconds, the way is blocked: motions report `failure` and the robot stands,
/// then they resume by themselves), `mode=NAME` (an operation mode other than `locomotion`, in
/// which motions are refused), `refuse-mobility` (every `mobility-parameters` key is refused
/// with an `error` naming it, as a firmware that knows none would).
///
/// Perception streams, each timed from its connection: `stream-stall=S:D` (from S seconds, for
/// D seconds, no frame is sent; the port stays open), `stream-cut=S` (the first connection of
/// each stream is closed after S seconds; a new start serves it again), `stream-torn=N` (every
/// Nth frame stops halfway through its data and the next frame follows), `stream-skew=N` (every
/// Nth frame's `T-base-to-stream` is scaled by 1.01: not rigid), `stream-garbage=N` (100 bytes
/// of garbage before every Nth frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    pub refuse: bool,
    pub drop_after_s: Option<f64>,
    pub fail_goto_s: Option<f64>,
    pub hunt_goto_s: Option<f64>,
    pub steal_after_s: Option<f64>,
    pub warn: bool,
    pub delay_ms: u64,
    pub keep_walking_on_disconnect: bool,
    pub half_open_after_s: Option<f64>,
    pub stall_after_s: Option<f64>,
    pub block: Option<(f64, f64)>,
    pub mode: Option<String>,
    pub refuse_mobility: bool,
    pub stream: StreamFaults,
}

/// The perception streams' faults (`stream-*` items of `--faults`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamFaults {
    pub stall: Option<(f64, f64)>,
    pub cut_after_s: Option<f64>,
    pub torn_every: Option<u64>,
    pub skew_every: Option<u64>,
    pub garbage_every: Option<u64>,
}

impl Faults {
    pub fn parse(spec: &str) -> Result<Faults, FaultError> {
        let mut f = Faults::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item.split_once('=').unwrap_or((item, ""));
            let bad = |why: String| FaultError {
                item: item.to_string(),
                why,
            };
            let num = |x: &str| {
                x.parse::<f64>()
                    .ok()
                    .filter(|n| n.is_finite() && *n >= 0.0)
                    .ok_or_else(|| bad(format!("`{x}` is not a number >= 0")))
            };
            let every = |x: &str| {
                x.parse::<u64>()
                    .ok()
                    .filter(|n| *n >= 1)
                    .ok_or_else(|| bad(format!("`{x}` is not a whole number >= 1")))
            };
            let span = |v: &str, form: &str| -> Result<(f64, f64), FaultError> {
                let (a, b) = v.split_once(':').ok_or_else(|| bad(form.into()))?;
                Ok((num(a)?, num(b)?))
            };
            match k {
                "refuse" => f.refuse = true,
                "refuse-mobility" => f.refuse_mobility = true,
                "stream-stall" => f.stream.stall = Some(span(v, "stream-stall=START:DURATION")?),
                "stream-cut" => f.stream.cut_after_s = Some(num(v)?),
                "stream-torn" => f.stream.torn_every = Some(every(v)?),
                "stream-skew" => f.stream.skew_every = Some(every(v)?),
                "stream-garbage" => f.stream.garbage_every = Some(every(v)?),
                "drop" => f.drop_after_s = Some(num(v)?),
                "fail-goto" => f.fail_goto_s = Some(num(v)?),
                "hunt-goto" => f.hunt_goto_s = Some(num(v)?),
                "steal" => f.steal_after_s = Some(num(v)?),
                "warn" => f.warn = true,
                "delay" => f.delay_ms = num(v)? as u64,
                "half-open" => f.half_open_after_s = Some(num(v)?),
                "stall" => f.stall_after_s = Some(num(v)?),
                "block" => f.block = Some(span(v, "block=START:DURATION")?),
                "mode" if !v.is_empty() => f.mode = Some(v.to_string()),
                "disconnect" => match v {
                    "keep" => f.keep_walking_on_disconnect = true,
                    "stand" => f.keep_walking_on_disconnect = false,
                    _ => return Err(bad("disconnect=keep or disconnect=stand".into())),
                },
                _ => {
                    return Err(bad(format!(
                        "unknown fault `{k}` (refuse, drop=S, fail-goto=S, hunt-goto=S, steal=S, warn, delay=MS, disconnect=keep|stand, half-open=S, stall=S, block=S:D, mode=NAME, refuse-mobility, stream-stall=S:D, stream-cut=S, stream-torn=N, stream-skew=N, stream-garbage=N)"
                    )));
                }
            }
        }
        Ok(f)
    }
}

/// A `--faults` item that cannot be used: the item as given and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fault `{item}`: {why}")]
pub struct FaultError {
    pub item: String,
    pub why: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fault_parses() {
        let f = Faults::parse(
            "refuse, drop=5,fail-goto=2,hunt-goto=7,steal=3,warn,delay=40,disconnect=keep,half-open=1.5,stall=2,block=3:4,mode=sitting,refuse-mobility,stream-stall=1:2,stream-cut=3,stream-torn=4,stream-skew=5,stream-garbage=6",
        )
        .unwrap();
        assert_eq!(
            f,
            Faults {
                refuse: true,
                drop_after_s: Some(5.0),
                fail_goto_s: Some(2.0),
                hunt_goto_s: Some(7.0),
                steal_after_s: Some(3.0),
                warn: true,
                delay_ms: 40,
                keep_walking_on_disconnect: true,
                half_open_after_s: Some(1.5),
                stall_after_s: Some(2.0),
                block: Some((3.0, 4.0)),
                mode: Some("sitting".into()),
                refuse_mobility: true,
                stream: StreamFaults {
                    stall: Some((1.0, 2.0)),
                    cut_after_s: Some(3.0),
                    torn_every: Some(4),
                    skew_every: Some(5),
                    garbage_every: Some(6),
                },
            }
        );
        assert_eq!(Faults::parse("").unwrap(), Faults::default());
        assert!(
            !Faults::parse("disconnect=stand")
                .unwrap()
                .keep_walking_on_disconnect
        );
    }

    #[test]
    fn a_bad_item_is_named_with_why() {
        for (spec, item, why) in [
            ("warn,explode", "explode", "unknown fault `explode`"),
            ("drop=x", "drop=x", "`x` is not a number"),
            ("stall=-1", "stall=-1", "`-1` is not a number >= 0"),
            ("delay=nan", "delay=nan", "not a number"),
            ("block=3", "block=3", "block=START:DURATION"),
            ("block=3:y", "block=3:y", "`y` is not a number"),
            ("disconnect=run", "disconnect=run", "disconnect=keep or"),
            ("mode=", "mode=", "unknown fault `mode`"),
            ("stream-torn=0", "stream-torn=0", "not a whole number >= 1"),
            (
                "stream-stall=2",
                "stream-stall=2",
                "stream-stall=START:DURATION",
            ),
        ] {
            let e = Faults::parse(spec).unwrap_err();
            assert_eq!(e.item, item, "{spec}");
            assert!(e.why.contains(why), "{spec}: {e}");
            assert!(e.to_string().starts_with(&format!("fault `{item}`")), "{e}");
        }
    }
}
