//! `datamule-fixture KIND [CHILD COMMAND LINE...]`: a misbehaving child
//! (see `datamule_testkit::fixture`). The child's own command line, which
//! a launch prefix is followed by, is ignored.

fn main() {
    let kind = std::env::args().nth(1).unwrap_or_default();
    std::process::exit(datamule_testkit::fixture::run(&kind));
}
