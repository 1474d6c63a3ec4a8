//! The copilot stepped by an external timer over latest-message devices (another thread owns
//! the simulated robot) records exactly what `run_episode` records on the simulator's own
//! devices, and a publisher that goes silent ends the episode on a timeout after the fault
//! policy's held cycles.

#[allow(dead_code)]
#[path = "../../examples/external_loop.rs"]
mod example;

use std::time::Duration;

use example::{Loop, run_direct, run_external};
use nestdex::copilot::{FaultSource, Outcome};
use nestdex::hardware::ErrorKind;

#[test]
fn an_externally_stepped_episode_equals_run_episode() {
    let reference = run_direct(3).unwrap();
    let how = Loop {
        realtime: false,
        // Generous: only a stalled machine would make a read wait this long.
        wait: Duration::from_secs(20),
        publisher_stops_after: None,
    };
    let external = run_external(3, how).unwrap();
    assert!(
        matches!(reference.outcome, Outcome::Labelled(_)),
        "{:?}",
        reference.outcome
    );
    assert!(reference.episode.len() > 300, "{}", reference.episode.len());
    assert_eq!(external.outcome, reference.outcome);
    assert_eq!(external.episode, reference.episode);
}

#[test]
fn a_silent_publisher_ends_the_episode_on_a_timeout() {
    let how = Loop {
        realtime: false,
        wait: Duration::from_millis(20),
        publisher_stops_after: Some(50),
    };
    let r = run_external(3, how).unwrap();
    let Outcome::Fault(f) = &r.outcome else {
        panic!("{:?}", r.outcome)
    };
    assert_eq!(
        (f.source, f.kind),
        (FaultSource::Leader, ErrorKind::Timeout)
    );
    let ep = &r.episode;
    // Steps 51–53 ran on readings 1–3 cycles old (within the age limit), 54–58 were held, the
    // sixth timeout in a row (step 59) ended the episode.
    assert_eq!(f.step, 59, "{f:?}");
    assert_eq!(ep.len(), 59);
    assert_eq!(ep.metadata["faults.held_cycles"], "5");
    assert_eq!(ep.metadata["faults.timeout"], "6");
}
