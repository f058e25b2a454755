//! What /proc says of a process tree: its processes, and their resident memory, for the
//! benches that measure the daemon with its Festival.

/// `pid` and all its descendants.
pub fn tree(pid: u32) -> Vec<u32> {
    // Children are listed per thread: Festival is restarted from the speaker's.
    let mut children = String::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        children += &std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
        children.push(' ');
    }
    let mut all = vec![pid];
    for child in children.split_whitespace().filter_map(|c| c.parse().ok()) {
        all.extend(tree(child));
    }
    all
}

/// The resident memory of `pid` alone, in KiB.
pub fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
        })
        .unwrap_or(0)
}

/// The resident memory of `pid` and all its descendants, in KiB.
pub fn tree_rss_kib(pid: u32) -> u64 {
    tree(pid).into_iter().map(rss_kib).sum()
}
