//! `datamule-rogue --run-dir DIR --attack messages|deliveries|abi`: attack a live run
//! (see `datamule_testkit::rogue`).

use std::process::ExitCode;

use datamule_wire::rundir::RunDir;

const USAGE: &str = "usage: datamule-rogue --run-dir DIR --attack messages|deliveries|abi";

fn main() -> ExitCode {
    datamule_wire::quiet_iceoryx2();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1));
    let (Some(dir), Some(attack)) = (value("--run-dir"), value("--attack")) else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    match datamule_testkit::rogue::attack(&RunDir::new(dir), attack) {
        Ok(r) => {
            println!("rogue: sent {} messages", r.sent);
            for (case, a) in &r.acks {
                println!(
                    "{case}: status {}, accepted {}, duplicates {}, rejected {}, forged {}",
                    a.status, a.accepted, a.duplicates, a.rejected, a.forged
                );
            }
            for (case, what) in &r.cases {
                println!("{case}: {what}");
            }
            // Stay (the samples with us) until told to go: the test closes
            // our standard input once the receivers have counted.
            use std::io::Read;
            let _ = std::io::stdin().read_to_end(&mut Vec::new());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("datamule-rogue: {e}");
            ExitCode::FAILURE
        }
    }
}
