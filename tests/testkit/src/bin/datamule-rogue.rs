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
            println!("rogue: sent {} messages; ledger accepted/rejected {:?}", r.sent, r.ledger_ack);
            for (case, a) in &r.acks {
                println!(
                    "{case}: accepted {}, duplicates {}, rejected {}, forged {}",
                    a.accepted, a.duplicates, a.rejected, a.forged
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("datamule-rogue: {e}");
            ExitCode::FAILURE
        }
    }
}
