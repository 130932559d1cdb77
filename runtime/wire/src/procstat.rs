//! A process as `/proc/PID/stat` shows it: the one reader of that file
//! (who a pid is, for authority; its state and CPU time, for the
//! watchdog and the bench).

/// The fields of `/proc/PID/stat` datamule reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcStat {
    /// The command name (`datamule`, or a launch prefix's).
    pub comm: String,
    /// `R` running or runnable, `S` asleep, `D` waiting on I/O, `T`
    /// stopped, `t` traced, `Z` dead, ...
    pub state: char,
    pub ppid: u32,
    /// User and system time, clock ticks.
    pub cpu_ticks: u64,
}

impl ProcStat {
    /// Process `pid` now (None: it is gone).
    pub fn of(pid: u32) -> Option<ProcStat> {
        ProcStat::parse(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
    }

    /// A `/proc/PID/stat` line: `pid (comm) state ppid ...`, utime and
    /// stime the 14th and 15th fields; comm may hold spaces and
    /// parentheses, so it ends at the last `)`.
    pub fn parse(stat: &str) -> Option<ProcStat> {
        let (open, close) = (stat.find('(')?, stat.rfind(')')?);
        let fields: Vec<&str> = stat.get(close + 1..)?.split_whitespace().collect();
        Some(ProcStat {
            comm: stat.get(open + 1..close)?.to_owned(),
            state: fields.first()?.chars().next()?,
            ppid: fields.get(1)?.parse().ok()?,
            cpu_ticks: fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stat_line_is_read_past_a_command_name_with_parentheses() {
        let line = "4242 (datamule (sink)) S 17 4242 4242 0 -1 4194560 100 0 0 0 12 30 0 0 20 0 3 0 1";
        let s = ProcStat::parse(line).unwrap();
        assert_eq!((s.comm.as_str(), s.state, s.ppid, s.cpu_ticks), ("datamule (sink)", 'S', 17, 42));
        assert_eq!(ProcStat::parse("garbage"), None);
        assert!(ProcStat::of(std::process::id()).is_some(), "this process");
        let me = ProcStat::parse(&std::fs::read_to_string("/proc/thread-self/stat").unwrap()).unwrap();
        assert_eq!(me.state, 'R', "this thread runs");
    }
}
