//! `probe echo TOPIC`: decoded messages, one a line.

use std::time::{Duration, Instant};

use datamule_wire::rundir::RunDir;
use serde_json::Value;

use crate::message::Tap;
use crate::{attach, ProbeError};

/// `probe echo` gives up after this long if fewer messages came.
const ECHO_FOR: Duration = Duration::from_secs(60);

/// `probe echo TOPIC`: decoded messages, as JSON lines or human lines.
pub fn echo(
    dir: &RunDir,
    topic: &str,
    count: usize,
    json_lines: bool,
    mut emit: impl FnMut(String),
) -> Result<(), ProbeError> {
    let (info, node) = attach(dir)?;
    let tap = Tap::open(&node, &info, topic)?;
    let mut shown = 0;
    let start = Instant::now();
    while shown < count && start.elapsed() < ECHO_FOR {
        let mut got = Vec::new();
        tap.drain(&mut got);
        for (_, m) in got.into_iter().take(count - shown) {
            let v = m.to_json();
            emit(if json_lines { v.to_string() } else { human(topic, &v) });
            shown += 1;
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            break;
        }
    }
    Ok(())
}

fn human(topic: &str, v: &Value) -> String {
    let h = &v["header"];
    let head = format!(
        "[{topic} from {}#{} seq {} t={:.2}]",
        h["sender"],
        h["incarnation"],
        h["seq"],
        h["sim_time"].as_f64().unwrap_or(0.0)
    );
    let mut body = v.as_object().cloned().unwrap_or_default();
    body.remove("header");
    let fields: Vec<String> = body.iter().map(|(k, x)| format!("{k}={x}")).collect();
    format!("{head} {}", fields.join(" "))
}
