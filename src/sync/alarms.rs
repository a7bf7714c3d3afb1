//! The operator's alarms (pure): from what the console sees each frame
//! (every robot's freshness, error against the leader and clock report, the
//! show's state), which alarms stand, and the events a show log keeps:
//! joins, losses, alarms raised and cleared. Time is any clock that moves
//! forward (the studio's), in seconds.

use std::collections::{BTreeMap, BTreeSet};

use super::health::ShowState;

/// Where alarms are raised (docs/operator.md gives them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// A robot further than this from the leader (or the group), ms ...
    pub out_of_sync_ms: f64,
    /// ... for longer than this, s, is out of sync; back within for as
    /// long (half this) clears it.
    pub out_of_sync_s: f64,
    /// A clock that reports a shortest round trip past this, s.
    pub max_round_trip_s: f64,
    /// A clock that reports an offset past this (either way), s: the
    /// estimate still works, but a clock this far off is a set-up to check.
    pub max_offset_s: f64,
    /// A split held this long, s, raises the alarm (a momentary split
    /// while a robot rejoins does not).
    pub split_s: f64,
    /// A joint this hot, °C (a NAO cuts a joint's stiffness near 75 °C).
    pub hot_c: f64,
    /// A battery this low, 0 to 1.
    pub low_battery: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            out_of_sync_ms: 10.0,
            out_of_sync_s: 3.0,
            max_round_trip_s: 0.25,
            max_offset_s: 10.0,
            split_s: 1.0,
            hot_c: 70.0,
            low_battery: 0.2,
        }
    }
}

/// Something wrong that the operator must see.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum Alarm {
    /// The emergency stop holds.
    Halted,
    /// The group is split (two groups or more).
    Split,
    /// The leader (the music) was there and has gone silent.
    LeaderLost,
    /// This robot was dancing and has gone silent.
    Lost(String),
    /// This robot has been out of sync for longer than the limit.
    OutOfSync(String),
    /// This robot's clock report is out of range (round trip or offset).
    Clock(String),
    /// This NAO fell.
    Fell(String),
    /// This NAO's agent has lost NAOqi (the robot is away or its bridge down).
    NaoqiLost(String),
    /// A joint of this NAO is too hot.
    Hot(String),
    /// This NAO's battery is low.
    LowBattery(String),
}

impl Alarm {
    /// What the console and the log say.
    pub fn text(&self) -> String {
        match self {
            Self::Halted => "emergency stop".into(),
            Self::Split => "the group is split".into(),
            Self::LeaderLost => "the leader (music) is lost".into(),
            Self::Lost(n) => format!("{n} lost"),
            Self::OutOfSync(n) => format!("{n} out of sync"),
            Self::Clock(n) => format!("{n}'s clock out of range"),
            Self::Fell(n) => format!("{n} fell"),
            Self::NaoqiLost(n) => format!("{n} has lost NAOqi"),
            Self::Hot(n) => format!("{n} is hot"),
            Self::LowBattery(n) => format!("{n}'s battery is low"),
        }
    }
}

/// One participant as the watchdog sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Seen<'a> {
    /// Its name.
    pub name: &'a str,
    /// The leader (the music), else a robot.
    pub leader: bool,
    /// Heard from lately.
    pub fresh: bool,
    /// Its error against the reference, ms.
    pub error_ms: f64,
    /// Its reported clock: (offset s, shortest round trip s).
    pub clock: Option<(f64, f64)>,
    /// What it said of its body (a real robot's telemetry).
    pub body: Option<&'a crate::protocol::Telemetry>,
}

/// What happened, for the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A robot (or the leader) is dancing that was not.
    Joined(String),
    /// An alarm was raised.
    Raised(Alarm),
    /// An alarm no longer holds.
    Cleared(Alarm),
}

impl Event {
    /// The log's text (its kind, raised or cleared, is the log's column).
    pub fn text(&self) -> String {
        match self {
            Self::Joined(n) => format!("{n} joined"),
            Self::Raised(a) | Self::Cleared(a) => a.text(),
        }
    }
}

/// Follows the console's picture frame by frame and raises or clears the
/// alarms.
#[derive(Debug, Clone, Default)]
pub struct Watchdog {
    /// The limits.
    pub limits: Limits,
    /// Who is dancing (fresh), by name.
    dancing: BTreeSet<String>,
    /// Since when each robot has been out of the limit (raising) or back
    /// within it (clearing a raised alarm).
    crossing: BTreeMap<String, f64>,
    split_since: Option<f64>,
    leader_seen: bool,
    active: BTreeSet<Alarm>,
    /// What an alarm had to add when it was last raised (the hot joint and
    /// its temperature), kept for its clearing's text too (one per alarm
    /// ever raised: a name and a kind).
    details: BTreeMap<Alarm, String>,
}

impl Watchdog {
    /// A watchdog with `limits`.
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            ..Self::default()
        }
    }

    /// The alarms that stand, most serious first.
    pub fn active(&self) -> impl Iterator<Item = &Alarm> {
        self.active.iter()
    }

    /// What the console says of alarm `a`: its text, with what it has to
    /// add while it stands (`nao3 is hot (LKneePitch 74 °C)`).
    pub fn describe(&self, a: &Alarm) -> String {
        match self.details.get(a) {
            Some(d) => format!("{} ({d})", a.text()),
            None => a.text(),
        }
    }

    /// The log's text of event `e`, with the alarm's details.
    pub fn describe_event(&self, e: &Event) -> String {
        match e {
            Event::Raised(a) | Event::Cleared(a) => self.describe(a),
            Event::Joined(_) => e.text(),
        }
    }

    /// Takes in the picture at `now`: every participant listed (a robot
    /// that has gone stays listed, stale, until the console forgets it),
    /// the show's state, and whether the emergency stop holds; returns
    /// what changed.
    pub fn update(&mut self, now: f64, seen: &[Seen<'_>], state: ShowState, halted: bool) -> Vec<Event> {
        let l = self.limits;
        let mut want: BTreeSet<Alarm> = BTreeSet::new();
        let mut events = Vec::new();
        if halted {
            want.insert(Alarm::Halted);
        }
        // Split, held.
        if state == ShowState::Split {
            let since = *self.split_since.get_or_insert(now);
            if now - since >= l.split_s || self.active.contains(&Alarm::Split) {
                want.insert(Alarm::Split);
            }
        } else {
            self.split_since = None;
        }
        let fresh_leader = seen.iter().any(|s| s.leader && s.fresh);
        self.leader_seen |= fresh_leader;
        // The leader lost: one was there, none is now (a stopped show with
        // the leader gone is still a lost leader; halted, it is expected).
        if self.leader_seen && !fresh_leader && !halted {
            want.insert(Alarm::LeaderLost);
        }
        let mut now_dancing = BTreeSet::new();
        for s in seen {
            let name = s.name.to_string();
            if s.fresh {
                now_dancing.insert(name.clone());
                if !self.dancing.contains(&name) {
                    events.push(Event::Joined(name.clone()));
                }
            } else if self.dancing.contains(&name) || self.active.contains(&Alarm::Lost(name.clone())) {
                // Was dancing, now silent (and still listed): lost, unless
                // the emergency stop stopped it.
                if !s.leader && !halted {
                    want.insert(Alarm::Lost(name.clone()));
                }
            }
            if let Some((offset, rtt)) = s.clock {
                if s.fresh && (rtt > l.max_round_trip_s || offset.abs() > l.max_offset_s) {
                    want.insert(Alarm::Clock(name.clone()));
                }
            }
            if let Some(b) = s.body.filter(|_| s.fresh) {
                if b.posture == crate::protocol::Posture::Fallen {
                    want.insert(Alarm::Fell(name.clone()));
                }
                if !b.link_up {
                    want.insert(Alarm::NaoqiLost(name.clone()));
                }
                // Raised at the limit, held until 3 °C under it (or 3 points
                // over the battery's): a reading that hovers at a limit
                // does not raise and clear it every second.
                if let Some((c, joint)) = &b.hottest {
                    let hot = Alarm::Hot(name.clone());
                    let limit = if self.active.contains(&hot) {
                        l.hot_c - 3.0
                    } else {
                        l.hot_c
                    };
                    if *c >= limit {
                        self.details.insert(hot.clone(), format!("{joint} {c:.0} °C"));
                        want.insert(hot);
                    }
                }
                let low = Alarm::LowBattery(name.clone());
                let limit = if self.active.contains(&low) {
                    l.low_battery + 0.03
                } else {
                    l.low_battery
                };
                if b.battery.is_some_and(|v| v < limit) {
                    want.insert(low);
                }
            }
            if s.leader {
                continue;
            }
            // Out of sync, with a hold both ways. Only a fresh robot in a
            // show that is playing counts (a paused or stopped show, or a
            // stale robot, has its own state or alarm).
            let counts = s.fresh && !halted && !matches!(state, ShowState::Stopped | ShowState::Gathering);
            let out = counts && s.error_ms.abs() > l.out_of_sync_ms;
            let raised = self.active.contains(&Alarm::OutOfSync(name.clone()));
            if counts && out != raised {
                let since = *self.crossing.entry(name.clone()).or_insert(now);
                let hold = if raised { l.out_of_sync_s / 2.0 } else { l.out_of_sync_s };
                let toggle = now - since >= hold;
                if toggle {
                    self.crossing.remove(&name);
                }
                if toggle != raised {
                    want.insert(Alarm::OutOfSync(name.clone()));
                }
            } else {
                self.crossing.remove(&name);
                if raised && counts {
                    want.insert(Alarm::OutOfSync(name.clone()));
                }
            }
        }
        self.dancing = now_dancing;
        self.crossing.retain(|n, _| seen.iter().any(|s| s.name == n));
        for a in self.active.difference(&want) {
            events.push(Event::Cleared(a.clone()));
        }

        for a in want.difference(&self.active) {
            events.push(Event::Raised(a.clone()));
        }
        self.active = want;
        events
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(name: &str, fresh: bool, error_ms: f64) -> Seen<'_> {
        Seen {
            name,
            leader: false,
            fresh,
            error_ms,
            clock: None,
            body: None,
        }
    }

    fn raised(events: &[Event]) -> Vec<Alarm> {
        events
            .iter()
            .filter_map(|e| match e {
                Event::Raised(a) => Some(a.clone()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_robot_out_of_sync_is_raised_after_the_hold_and_cleared_after_half_of_it() {
        let mut w = Watchdog::default();
        let s = ShowState::Degraded;
        let joined = w.update(0.0, &[robot("a", true, 0.0), robot("b", true, 2.0)], s, false);
        assert_eq!(joined, vec![Event::Joined("a".into()), Event::Joined("b".into())]);
        // 40 ms off: nothing for 3 s, then the alarm.
        assert!(w
            .update(1.0, &[robot("a", true, 0.0), robot("b", true, 40.0)], s, false)
            .is_empty());
        assert!(w
            .update(3.9, &[robot("a", true, 0.0), robot("b", true, 40.0)], s, false)
            .is_empty());
        let e = w.update(4.1, &[robot("a", true, 0.0), robot("b", true, -40.0)], s, false);
        assert_eq!(raised(&e), vec![Alarm::OutOfSync("b".into())]);
        // A blip back within does not clear it; 1.5 s within does.
        assert!(w
            .update(4.5, &[robot("a", true, 0.0), robot("b", true, 5.0)], s, false)
            .is_empty());
        assert!(w
            .update(4.6, &[robot("a", true, 0.0), robot("b", true, 30.0)], s, false)
            .is_empty());
        assert!(w
            .update(5.0, &[robot("a", true, 0.0), robot("b", true, 5.0)], s, false)
            .is_empty());
        let e = w.update(6.6, &[robot("a", true, 0.0), robot("b", true, 5.0)], s, false);
        assert_eq!(e, vec![Event::Cleared(Alarm::OutOfSync("b".into()))]);
        // A blip out does not raise it.
        assert!(w
            .update(7.0, &[robot("a", true, 0.0), robot("b", true, 50.0)], s, false)
            .is_empty());
        assert!(w
            .update(7.1, &[robot("a", true, 0.0), robot("b", true, 1.0)], s, false)
            .is_empty());
        assert!(w
            .update(11.0, &[robot("a", true, 0.0), robot("b", true, 1.0)], s, false)
            .is_empty());
        assert_eq!(w.active().count(), 0);
    }

    #[test]
    fn lost_robots_and_leader_split_clock_and_halt() {
        let mut w = Watchdog::default();
        let music = |fresh| Seen {
            name: "music",
            leader: true,
            fresh,
            error_ms: 0.0,
            clock: None,
            body: None,
        };
        w.update(0.0, &[music(true), robot("a", true, 0.0)], ShowState::InSync, false);
        // a goes silent (listed, stale): lost; it comes back: cleared and joined.
        let e = w.update(1.0, &[music(true), robot("a", false, 0.0)], ShowState::Gathering, false);
        assert_eq!(raised(&e), vec![Alarm::Lost("a".into())]);
        assert!(w
            .update(1.5, &[music(true), robot("a", false, 0.0)], ShowState::Gathering, false)
            .is_empty());
        let e = w.update(2.0, &[music(true), robot("a", true, 0.0)], ShowState::InSync, false);
        assert!(e.contains(&Event::Cleared(Alarm::Lost("a".into()))), "{e:?}");
        assert!(e.contains(&Event::Joined("a".into())), "{e:?}");
        // Forgotten (no longer listed): the loss is cleared, not kept forever.
        w.update(2.5, &[music(true), robot("a", false, 0.0)], ShowState::Gathering, false);
        let e = w.update(3.0, &[music(true)], ShowState::Gathering, false);
        assert_eq!(e, vec![Event::Cleared(Alarm::Lost("a".into()))]);
        // The music gone: the leader lost.
        let e = w.update(4.0, &[music(false), robot("b", true, 0.0)], ShowState::InSync, false);
        assert!(raised(&e).contains(&Alarm::LeaderLost), "{e:?}");
        // A split held for a second.
        let two = [robot("b", true, 0.0), robot("c", true, 500.0)];
        assert!(raised(&w.update(5.0, &two, ShowState::Split, false)).is_empty());
        assert_eq!(
            raised(&w.update(6.1, &two, ShowState::Split, false)),
            vec![Alarm::Split]
        );
        // A clock with a long round trip.
        let far = Seen {
            clock: Some((0.5, 0.4)),
            ..robot("d", true, 0.0)
        };
        let e = w.update(7.0, &[far], ShowState::InSync, false);
        assert!(raised(&e).contains(&Alarm::Clock("d".into())), "{e:?}");
        // A NAO's body: fallen, hot, low, NAOqi lost.
        let body = crate::protocol::Telemetry {
            battery: Some(0.12),
            hottest: Some((74.0, "RKneePitch".into())),
            stiffness: Some(1.0),
            posture: crate::protocol::Posture::Fallen,
            link_up: false,
        };
        let nao = Seen {
            body: Some(&body),
            ..robot("n", true, 0.0)
        };
        let e = w.update(7.5, &[nao], ShowState::InSync, false);
        let r = raised(&e);
        for a in [
            Alarm::Fell("n".into()),
            Alarm::NaoqiLost("n".into()),
            Alarm::Hot("n".into()),
            Alarm::LowBattery("n".into()),
        ] {
            assert!(r.contains(&a), "{a:?} not raised: {e:?}");
        }
        let well = crate::protocol::Telemetry {
            battery: Some(0.8),
            hottest: Some((45.0, "RKneePitch".into())),
            stiffness: Some(1.0),
            posture: crate::protocol::Posture::Standing,
            link_up: true,
        };
        assert_eq!(w.describe(&Alarm::Hot("n".into())), "n is hot (RKneePitch 74 °C)");
        // Cooling to 68 °C, battery at 21 %: held (3 under the limit, 3
        // points over); a degree more does not raise it again.
        let cooling = crate::protocol::Telemetry {
            battery: Some(0.21),
            hottest: Some((68.0, "RKneePitch".into())),
            ..body.clone()
        };
        let nao = Seen {
            body: Some(&cooling),
            ..robot("n", true, 0.0)
        };
        let e = w.update(7.6, &[nao], ShowState::InSync, false);
        assert!(
            !e.iter()
                .any(|e| matches!(e, Event::Cleared(Alarm::Hot(_)) | Event::Cleared(Alarm::LowBattery(_)))),
            "{e:?}"
        );
        let nao = Seen {
            body: Some(&well),
            ..robot("n", true, 0.0)
        };
        let e = w.update(7.8, &[nao], ShowState::InSync, false);
        assert_eq!(e.iter().filter(|e| matches!(e, Event::Cleared(_))).count(), 4, "{e:?}");
        // Halted: the stop stands, the robots it stopped are not "lost".
        let e = w.update(8.0, &[robot("d", false, 0.0)], ShowState::Gathering, true);
        assert_eq!(raised(&e), vec![Alarm::Halted]);
        assert!(!w.active().any(|a| matches!(a, Alarm::Lost(_))));
    }
}
