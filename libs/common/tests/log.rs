//! A process's warnings and errors on its `<process>/log` service, over real shared memory:
//! rate-limited, the excess announced in the next line, info left out.

use perch_common::{init_logging, start_log_service, PerchNode, LOG_LINES_PER_S};
use perch_ipc::{LogLevel, LogLine, Topic};
use std::time::{Duration, Instant};

fn drain(r: &perch_common::Reader<LogLine>, want: usize, within: Duration) -> Vec<LogLine> {
    let t0 = Instant::now();
    let mut got = Vec::new();
    while got.len() < want && t0.elapsed() < within {
        match r.next() {
            Some(l) => got.push(l),
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    // and nothing more arrives
    std::thread::sleep(Duration::from_millis(100));
    while let Some(l) = r.next() {
        got.push(l);
    }
    got
}

#[test]
fn warnings_and_errors_are_published_at_most_n_per_second_with_the_losses_counted() {
    init_logging(Some("info"));
    let ns = format!("log{}", std::process::id());
    let node = PerchNode::new("log-test", &ns).expect("node");
    let reader = node
        .reader_buffered::<LogLine>(Topic::Log("logtest"), 64)
        .expect("reader");
    let service = start_log_service("logtest", &ns);
    // the publishing thread opens its service: wait for its publisher
    std::thread::sleep(Duration::from_millis(300));

    tracing::info!("an info line is not published");
    for i in 0..25 {
        tracing::warn!(i, who = "test", "warning {i}");
    }
    let n = LOG_LINES_PER_S as usize;
    let got = drain(&reader, n, Duration::from_secs(3));
    assert_eq!(got.len(), n, "{got:?}");
    assert_eq!(got[0].message(), "warning 0 i=0 who=\"test\"");
    assert_eq!(got[0].process(), "logtest");
    assert_eq!(got[0].level(), Ok(LogLevel::Warn));
    assert!(got[0].file().ends_with("log.rs"), "{}", got[0].file());
    assert!(got[0].line > 0);
    assert_eq!(got[0].target(), "log");
    assert!(got.iter().all(|l| l.dropped == 0));
    assert!(got.windows(2).all(|w| w[1].seq == w[0].seq + 1));

    // a second later, the next line carries the 15 that were over the rate
    std::thread::sleep(Duration::from_millis(1100));
    tracing::error!("an error after the burst");
    let got = drain(&reader, 1, Duration::from_secs(3));
    assert_eq!(got.len(), 1, "{got:?}");
    assert_eq!(got[0].level(), Ok(LogLevel::Error));
    assert_eq!(got[0].message(), "an error after the burst");
    assert_eq!(got[0].dropped, 25 - LOG_LINES_PER_S);

    // once the service is dropped, nothing is published (and logging goes on)
    drop(service);
    tracing::warn!("after the service");
    assert!(drain(&reader, 1, Duration::from_millis(200)).is_empty());
}
