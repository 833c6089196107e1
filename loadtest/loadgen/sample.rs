//! A process's RSS, open file descriptors and threads, from /proc.

pub(crate) fn proc_sample(pid: u32) -> (Option<f64>, Option<usize>, Option<usize>) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .ok()
        .map(|d| d.count());
    (
        field("VmRSS:").map(|kb| kb / 1024.0),
        fds,
        field("Threads:").map(|t| t as usize),
    )
}
