//! Replays fuzz inputs outside libFuzzer and shows what they are:
//! `cargo run --release --example replay -- TARGET FILE...` (TARGET: scenario, scenario_toml,
//! mavlink_input). For `scenario_toml` it prints the edited scenario first.
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let target = args.next().expect("usage: replay TARGET FILE...");
    for path in args {
        let data = std::fs::read(&path).unwrap();
        let start = Instant::now();
        match target.as_str() {
            "scenario" => println!("{path}: {:?}", igc_fuzz::scenario_bytes(&data)),
            "scenario_toml" => {
                let text = igc_fuzz::mutated_scenario(&data);
                println!("{path}:\n{}", text.as_deref().unwrap_or("(no text)"));
                println!("{:?}", igc_fuzz::scenario_toml(&data));
            }
            "mavlink_input" => println!("{path}: {:?}", igc_fuzz::mavlink_input(&data)),
            _ => panic!("unknown target {target}"),
        }
        println!("({:.3} s)", start.elapsed().as_secs_f64());
    }
}
