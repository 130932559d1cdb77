//! The topic table in `docs/architecture.md` is the table a program walks
//! (`topic::all`), rendered: a topic added, renamed or given other roles
//! or limits fails here until the page says so too. On a failure the
//! message is the table to paste.

use datamule_abi::topic::{self, Instances, Pattern, Role, RunSize, Scope, TopicInfo};

/// A run of sizes told apart from each other, so a history sized from
/// one of them is named by it.
const SIZE: RunSize = RunSize { uavs: 3, sinks: 700, sink_procs: 5, sinks_per_proc: 140 };

fn roles(rs: &[Role]) -> String {
    let name = |r: &Role| match r {
        Role::Sink => "sink processes".to_owned(),
        Role::Uav => "UAVs".to_owned(),
        r => r.name().to_owned(),
    };
    rs.iter().map(name).collect::<Vec<_>>().join(", ")
}

fn row(t: &TopicInfo) -> String {
    let key = match t.instances {
        Instances::One => "",
        Instances::PerUav => "/U",
        Instances::PerSinkProcess => "/K",
    };
    let mut pattern = match t.pattern {
        Pattern::PublishSubscribe => "pub-sub",
        Pattern::RequestResponse => "request-response",
        Pattern::Event => "event",
    }
    .to_owned();
    match t.instances {
        Instances::PerUav => pattern += ", one per UAV",
        Instances::PerSinkProcess => pattern += ", one per sink process",
        Instances::One => {}
    }
    if t.scope == Scope::Replay {
        pattern += " (a replay only)";
    }
    let l = (t.limits)(&SIZE);
    let kept = match t.pattern {
        Pattern::Event => "-".to_owned(),
        _ => {
            let mut k = if l.lossless { "lossless" } else { "latest wins" }.to_owned();
            match l.history {
                0 => {}
                h if h == SIZE.sinks_per_proc => k += ", history per sink it hosts",
                h if h == SIZE.watermark_chunks() => k += ", history per watermark message",
                h => k += &format!(", history {h}"),
            }
            k
        }
    };
    format!("| `{}{key}` | {pattern} | {} | {} | {kept} |", t.name, roles(t.senders), roles(t.receivers))
}

#[test]
fn the_architecture_page_lists_every_topic_as_the_table_has_it() {
    let mut want =
        vec!["| topic | pattern | senders | receivers | kept |".to_owned(), "| --- | --- | --- | --- | --- |".into()];
    want.extend(topic::all().iter().map(row));
    let page = include_str!("../../../docs/architecture.md");
    let (start, end) = ("<!-- topic table: runtime/abi/tests/docs.rs -->", "<!-- end of topic table -->");
    let have: Vec<String> = page
        .split(start)
        .nth(1)
        .and_then(|rest| rest.split(end).next())
        .map(|t| t.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_owned).collect())
        .unwrap_or_default();
    assert!(have == want, "docs/architecture.md's topic table should read:\n{start}\n{}\n{end}", want.join("\n"));
}
