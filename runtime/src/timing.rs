//! Real-time helpers every loop shares: absolute-deadline sleeps on `CLOCK_MONOTONIC`,
//! SCHED_FIFO through `thread-priority` with memory locked, and deadline monitoring with
//! hdrhistogram.
//!
//! Histogram values are nanoseconds (3 significant digits, 1 ns to 10 s, fixed size so recording
//! never allocates). Files (a contract): `OUT/latency/<process>.<metric>.hlog` in HdrHistogram's
//! interval-log format (max column in microseconds), and per process `OUT/latency/<process>.json`
//! which the launcher merges into `OUT/latency.json`.

use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, SystemTime};

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute: no drift).
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: clock_nanosleep reads the timespec we own; no remainder with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

/// Pins a process (or, with `pid` 0, the calling thread) to one cpu; a cpu this process may not
/// run on is an error naming the ones it may ([`check_cpu`]), not a panic (found trying the
/// stack: `--pin inner=1024` aborted in `CPU_SET`).
pub fn pin_to_cpu(pid: i32, cpu: usize) -> std::io::Result<()> {
    check_cpu(cpu).map_err(|m| std::io::Error::new(std::io::ErrorKind::InvalidInput, m))?;
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it (`cpu` is below
    // CPU_SETSIZE: `check_cpu` found it in the set).
    let r = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The cpus this process may run on (its affinity), ascending; empty if the kernel does not
/// say.
pub fn usable_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set that sched_getaffinity fills; CPU_ISSET
    // reads below CPU_SETSIZE only.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// `Ok` if this process may run on `cpu`; else an error that lists the cpus it may run on.
/// For whatever takes a cpu from a user (the launcher's `--pin`), before it starts anything.
pub fn check_cpu(cpu: usize) -> Result<(), String> {
    let usable = usable_cpus();
    if usable.contains(&cpu) {
        Ok(())
    } else {
        Err(format!(
            "no cpu {cpu} to run on: this machine's usable cpus are {}",
            cpu_list(&usable)
        ))
    }
}

/// `0-3,6` for `[0, 1, 2, 3, 6]`, as `taskset` and `/sys` write cpu lists.
fn cpu_list(cpus: &[usize]) -> String {
    if cpus.is_empty() {
        return "unknown".into();
    }
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for &c in cpus {
        match runs.last_mut() {
            Some((_, end)) if *end + 1 == c => *end = c,
            _ => runs.push((c, c)),
        }
    }
    runs.iter()
        .map(|&(a, b)| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            }
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Puts the calling thread on SCHED_FIFO at `priority` (1-99) and locks memory. Without the
/// permission (not root, no CAP_SYS_NICE) it changes nothing and says why.
pub fn enter_realtime(priority: u8) -> Result<(), String> {
    use thread_priority::unix::{
        set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
        ThreadSchedulePolicy,
    };
    use thread_priority::ThreadPriority;
    let p = ThreadPriority::Crossplatform(
        priority
            .clamp(1, 99)
            .try_into()
            .map_err(|e| format!("{e:?}"))?,
    );
    set_thread_priority_and_policy(
        thread_native_id(),
        p,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("SCHED_FIFO {priority} refused ({e:?}): running at normal priority"))?;
    // SAFETY: mlockall only changes this process's paging.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(format!(
            "SCHED_FIFO {priority} set, but mlockall failed: {}",
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

/// What `latency.json` holds per process and metric.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MetricStats {
    /// Values recorded.
    pub count: u64,
    /// Median, us.
    pub p50_us: f64,
    /// 90th percentile, us.
    pub p90_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// 99.9th percentile, us.
    pub p999_us: f64,
    /// Largest value, us.
    pub max_us: f64,
    /// Values over the budget.
    pub misses: u64,
    /// The budget misses are counted against, us (none for metrics without one).
    pub budget_us: Option<f64>,
}

struct Metric {
    name: &'static str,
    hist: Histogram<u64>,
    budget_ns: Option<u64>,
    misses: u64,
}

/// The histograms of one process.
pub struct Monitor {
    process: String,
    metrics: Vec<Metric>,
    started: SystemTime,
    started_mono: Duration,
}

/// Metric names (a contract).
pub mod metric {
    /// How late a process woke: after its deadline, or after the state that triggered it.
    pub const WAKE: &str = "wake";
    /// From the inputs in hand to the output sent.
    pub const COMPUTE: &str = "compute";
    /// The age of the input a step used.
    pub const INPUT_AGE: &str = "input_age";
    /// From the triggering state's publish to the output's.
    pub const RESPONSE: &str = "response";
    /// From a state's publish to the command computed from it reaching the plant's slot.
    pub const SENSOR_TO_ACTUATOR: &str = "sensor_to_actuator";
}

/// A handle on one metric of a [`Monitor`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MetricId(usize);

impl Monitor {
    /// No metrics yet, for `process`.
    pub fn new(process: &str) -> Monitor {
        Monitor {
            process: process.to_string(),
            metrics: Vec::new(),
            started: SystemTime::now(),
            started_mono: Duration::from_nanos(crate::ipc::monotonic_ns()),
        }
    }

    /// Adds the metric `name`, with an optional budget, ns (a value over it is a miss).
    pub fn metric(&mut self, name: &'static str, budget_ns: Option<u64>) -> MetricId {
        self.metrics.push(Metric {
            name,
            // 1 ns .. 10 s at 3 significant digits: bounded, never resized.
            hist: Histogram::new_with_bounds(1, 10_000_000_000, 3).unwrap_or_else(|_| {
                Histogram::new(3).unwrap_or_else(|_| unreachable!("3 digits is valid"))
            }),
            budget_ns,
            misses: 0,
        });
        MetricId(self.metrics.len() - 1)
    }

    /// Records `ns` on `metric`.
    pub fn record(&mut self, metric: MetricId, ns: u64) {
        if let Some(m) = self.metrics.get_mut(metric.0) {
            m.hist.saturating_record(ns.max(1));
            if m.budget_ns.is_some_and(|b| ns > b) {
                m.misses += 1;
            }
        }
    }

    /// Each metric's figures, in the order they were added.
    pub fn stats(&self) -> Vec<(&'static str, MetricStats)> {
        self.metrics
            .iter()
            .map(|m| {
                let q = |q: f64| m.hist.value_at_quantile(q) as f64 / 1000.0;
                (
                    m.name,
                    MetricStats {
                        count: m.hist.len(),
                        p50_us: q(0.5),
                        p90_us: q(0.9),
                        p99_us: q(0.99),
                        p999_us: q(0.999),
                        max_us: m.hist.max() as f64 / 1000.0,
                        misses: m.misses,
                        budget_us: m.budget_ns.map(|b| b as f64 / 1000.0),
                    },
                )
            })
            .collect()
    }

    /// Writes `OUT/latency/<process>.<metric>.hlog` and `OUT/latency/<process>.json`.
    pub fn write(&self, out: &Path) -> Result<(), crate::error::Error> {
        let dir = out.join("latency");
        std::fs::create_dir_all(&dir)?;
        let elapsed =
            Duration::from_nanos(crate::ipc::monotonic_ns()).saturating_sub(self.started_mono);
        for m in &self.metrics {
            let path = dir.join(format!("{}.{}.hlog", self.process, m.name));
            let mut file = std::io::BufWriter::new(std::fs::File::create(&path)?);
            let mut serializer = V2DeflateSerializer::new();
            let mut log = IntervalLogWriterBuilder::new()
                .add_comment(&format!("igc {} {} (values in ns)", self.process, m.name))
                .with_start_time(self.started)
                .with_base_time(self.started)
                .with_max_value_divisor(1000.0)
                .begin_log_with(&mut file, &mut serializer)?;
            log.write_histogram(&m.hist, Duration::ZERO, elapsed, None)
                .map_err(|e| format!("{}: {e:?}", path.display()))?;
        }
        let stats: std::collections::BTreeMap<&str, MetricStats> =
            self.stats().into_iter().collect();
        std::fs::write(
            dir.join(format!("{}.json", self.process)),
            serde_json::to_string_pretty(&stats)? + "\n",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_over_the_budget_are_misses_and_quantiles_are_in_microseconds() {
        let mut m = Monitor::new("t");
        let compute = m.metric("compute", Some(500_000));
        let wake = m.metric("wake", None);
        for ns in [100_000, 200_000, 600_000] {
            m.record(compute, ns);
        }
        m.record(wake, 5_000_000);
        let s = m.stats();
        assert_eq!(s[0].1.count, 3);
        assert_eq!(s[0].1.misses, 1);
        assert!((s[0].1.p50_us - 200.0).abs() < 1.0);
        assert!((s[0].1.max_us - 600.0).abs() < 1.0);
        assert_eq!(s[1].1.misses, 0);
    }

    #[test]
    fn interval_log_is_read_back_by_hdrhistogram() {
        let mut m = Monitor::new("t");
        let wake = m.metric("wake", None);
        for ns in 1..=1000u64 {
            m.record(wake, ns * 1000);
        }
        let dir = std::env::temp_dir().join(format!("igc-timing-{}", std::process::id()));
        m.write(&dir).unwrap();
        let text = std::fs::read(dir.join("latency/t.wake.hlog")).unwrap();
        let entries: Vec<_> =
            hdrhistogram::serialization::interval_log::IntervalLogIterator::new(&text)
                .filter_map(|e| match e {
                    Ok(hdrhistogram::serialization::interval_log::LogEntry::Interval(h)) => {
                        Some(h.max())
                    }
                    _ => None,
                })
                .collect();
        assert_eq!(entries.len(), 1);
        assert!((entries[0] - 1000.0).abs() < 2.0, "max {} us", entries[0]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_cpu_out_of_range_is_an_error_listing_the_usable_ones() {
        // Found trying the stack: `--pin inner=1024` panicked in CPU_SET (abort, rc 134);
        // `--pin inner=7` on 2 cpus only warned.
        let usable = usable_cpus();
        assert!(!usable.is_empty());
        assert_eq!(check_cpu(usable[0]), Ok(()));
        for cpu in [1024, 7777, usize::MAX, usable.last().unwrap() + 1] {
            let e = check_cpu(cpu).unwrap_err();
            assert!(e.contains(&format!("no cpu {cpu}")), "{e}");
            assert!(e.contains(&cpu_list(&usable)), "{e}");
            let e = pin_to_cpu(0, cpu).unwrap_err();
            assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        }
        assert_eq!(cpu_list(&[0, 1, 2, 3, 6, 8, 9]), "0-3,6,8-9");
        assert_eq!(cpu_list(&[5]), "5");
    }

    #[test]
    fn sleep_until_a_past_deadline_returns_at_once() {
        let t = std::time::Instant::now();
        sleep_until(crate::ipc::monotonic_ns().saturating_sub(1_000_000));
        sleep_until(crate::ipc::monotonic_ns() + 2_000_000);
        let e = t.elapsed();
        assert!(
            e >= Duration::from_millis(2) && e < Duration::from_secs(1),
            "{e:?}"
        );
    }
}
