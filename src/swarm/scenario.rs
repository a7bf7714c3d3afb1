//! Scenario files: a [`SwarmConfig`] written as RON (`chorus swarm --scenario FILE`).
//!
//! Every field is optional and named as in [`SwarmConfig`] (seconds, not the
//! command line's milliseconds); unknown fields are errors, so a typo never
//! silently runs the default.

use std::path::{Path, PathBuf};

use super::SwarmConfig;

/// Why a scenario file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The file is not a valid scenario.
    #[error(transparent)]
    Syntax(#[from] crate::fsutil::RonSyntaxError),
}

/// Reads a scenario file.
pub fn load_scenario(path: &Path) -> Result<SwarmConfig, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_scenario(&text, &path.display().to_string())
}

/// Parses a scenario; `origin` names it in errors.
pub fn parse_scenario(text: &str, origin: &str) -> Result<SwarmConfig, ScenarioError> {
    Ok(crate::fsutil::parse_ron::<SwarmConfig>(text, origin)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::swarm::Event;
    use crate::sync::Prediction;

    #[test]
    fn fields_left_out_keep_their_defaults() {
        let c = parse_scenario(
            "(robots: 12, latency_s: 0.05, prediction: rotation, events: [Fall(robot: \"r3\", t: 10.0), Outage(from: 20.0, to: 30.0)])",
            "t",
        )
        .expect("valid scenario");
        assert_eq!(c.robots, 12);
        assert_eq!(c.latency_s, 0.05);
        assert_eq!(c.prediction, Prediction::Rotation);
        assert_eq!(c.period_s, SwarmConfig::default().period_s);
        assert_eq!(
            c.events,
            vec![
                Event::Fall {
                    robot: "r3".into(),
                    t: 10.0
                },
                Event::Outage { from: 20.0, to: 30.0 }
            ]
        );
    }

    #[test]
    fn errors_say_where_and_what() {
        let e = parse_scenario("(\n  robots: 4,\n  latncy_s: 0.1,\n)", "bad.ron").expect_err("typo");
        let text = e.to_string();
        assert!(text.starts_with("bad.ron:3:"), "{text}");
        assert!(text.contains("latncy_s"), "{text}");
        let e = parse_scenario("(robots: \"many\")", "bad.ron").expect_err("wrong type");
        assert!(e.to_string().starts_with("bad.ron:1:"), "{e}");
        let e = parse_scenario("(events: [Fall(robot: \"r1\")])", "bad.ron").expect_err("missing t");
        // It names the field that is missing, not just any `t`.
        assert!(e.to_string().contains("`t`"), "{e}");
        assert!(e.to_string().starts_with("bad.ron:1:"), "{e}");
    }
}
