//! AFL++ harness: `plpp-fuzz TARGET` feeds AFL's inputs to the fuzz target
//! of that name (`plpp::fuzz::TARGETS`). A panic or an abort is a finding;
//! an `Err` is the correct answer to bad bytes.

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    let Some(target) = plpp::fuzz::target(&name) else {
        let names: Vec<&str> = plpp::fuzz::TARGETS.iter().map(|(n, _)| *n).collect();
        eprintln!("usage: plpp-fuzz TARGET (one of {})", names.join(", "));
        std::process::exit(2);
    };
    afl::fuzz!(|data: &[u8]| {
        let _ = target(data);
    });
}
