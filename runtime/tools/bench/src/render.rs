//! The printed report.

use crate::stats::{Case, TRIALS};
use crate::BenchReport;

/// The printed table.
pub fn render(r: &BenchReport) -> String {
    let mut s = format!("machine: {}\n", r.machine);
    let table = |s: &mut String, title: &str, cases: &[Case]| {
        if cases.is_empty() {
            return;
        }
        s.push_str(&format!("\n{title}\n{:<24} {:>9} {:>9} {:>9} {:>9}\n", "transport", "bytes", "p50", "p99", "max"));
        for c in cases {
            s.push_str(&format!(
                "{:<24} {:>9} {:>9.1} {:>9.1} {:>9.1}\n",
                c.transport, c.bytes, c.us.p50, c.us.p99, c.us.max
            ));
        }
    };
    table(&mut s, "one hop, event-driven (us, half the round trip)", &r.hop);
    table(&mut s, "bulk hand-over, written once and read in place, 8-byte ack (us, round trip)", &r.bulk);
    table(&mut s, "busy-poll floor: one hop, raw iceoryx2 (us, half the round trip)", &r.floor);
    if !r.answer.is_empty() {
        s.push_str(&format!(
            "\nanswer wait on the request-response paths (us, round trip; CPU us of both sides per round trip)\n\
             {:<9} {:<11} {:<10} {:>9} {:>9} {:>9} {:>9}\n",
            "path", "threads", "wait", "p50", "p99", "max", "CPU"
        ));
        for c in &r.answer {
            s.push_str(&format!(
                "{:<9} {:<11} {:<10} {:>9.1} {:>9.1} {:>9.1} {:>9.1}\n",
                c.path,
                c.placement,
                c.wait,
                c.round_trip_us.p50,
                c.round_trip_us.p99,
                c.round_trip_us.max,
                c.cpu_us_per_round_trip
            ));
        }
    }
    if !r.handover.is_empty() {
        s.push_str(&format!(
            "\nhand-over from a sink buffer into the UAV's memory, the run's code (us, round trip)\n\
             {:<17} {:>9} {:>9} {:>9} {:>9}\n",
            "transport", "readings", "p50", "p99", "max"
        ));
        for c in &r.handover {
            s.push_str(&format!(
                "{:<17} {:>9} {:>9.1} {:>9.1} {:>9.1}\n",
                c.transport,
                format!("{} x {} KiB", c.readings, c.bytes_per_reading >> 10),
                c.round_trip_us.p50,
                c.round_trip_us.p99,
                c.round_trip_us.max
            ));
        }
    }
    if let Some(p) = &r.payload {
        s.push_str(&format!(
            "\na run with 1 MiB readings ({}, {} rounds, {:.1} s): {} delivered, {}/s, {:.2} CPU s per GiB \
             (all processes); accounting {}, lost {}, MAC refused {}\n",
            p.scenario,
            p.rounds,
            p.wall_seconds,
            datamule_supervisor::summary::human_bytes(p.bytes_delivered as f64),
            datamule_supervisor::summary::human_bytes(p.bytes_per_s),
            p.cpu_s_per_gib,
            if p.accounting_holds { "holds" } else { "BROKEN" },
            p.lost,
            p.forged_refused
        ));
    }
    if !r.replan.is_empty() {
        s.push_str(&format!(
            "\nlive re-plan latency (us)\n{:<16} {:>6} {:>5} {:>6}  {:<36} {:>6} {:>8} {:>8} {:>8}\n",
            "network", "sinks", "UAVs", "procs", "path", "count", "p50", "p99", "p99.9"
        ));
        for c in &r.replan {
            let mut rows = vec![("allocator: event in -> sent".to_owned(), &c.allocator_us)];
            rows.extend(c.allocator_by_trigger_us.iter().map(|(k, v)| (format!("  {k}"), v)));
            rows.extend(c.allocator_read_by_trigger_us.iter().map(|(k, v)| (format!("  {k}: published -> read"), v)));
            rows.push(("event -> at the UAV".to_owned(), &c.end_to_end_event_us));
            rows.extend(
                c.end_to_end_by_trigger_us.iter().map(|(k, v)| (format!("  {}", k.trim_end_matches("->uav")), v)),
            );
            rows.push(("  of which assignment -> at the UAV".to_owned(), &c.assignment_to_uav_us));
            for (path, x) in rows {
                s.push_str(&format!(
                    "{:<16} {:>6} {:>5} {:>6}  {:<36} {:>6} {:>8.0} {:>8.0} {:>8.0}\n",
                    c.network, c.sinks, c.uavs, c.processes, path, x.count, x.p50, x.p99, x.p999
                ));
            }
            s.push_str(&format!(
                "{:<16} ({:.0} s at {} scenario minutes per second)\n",
                c.network, c.seconds, c.time_scale
            ));
        }
    }
    s.push_str(&format!(
        "\n(each transport figure: the median over {TRIALS} interleaved trials; max over all)\nratios\n"
    ));
    for (k, v) in &r.ratios {
        s.push_str(&format!("  {k}: {v:.2}\n"));
    }
    if !r.idle_cpu_percent.is_empty() {
        s.push_str("\nidle CPU over 10 s, % of one core per process (nothing to do: time scale 0.001)\n");
        for (k, v) in &r.idle_cpu_percent {
            s.push_str(&format!("  {k:<10} {v:.2}%\n"));
        }
    }
    s
}
