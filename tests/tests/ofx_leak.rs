//! 1000 createInstance/destroyInstance cycles of both nodes through the real ABI must not grow the
//! process's memory. Its own test binary, so no other test allocates meanwhile. The exact check
//! re-runs that test under valgrind's leak checker (installed by `.ci/setup`; required in CI
//! through `BODYRESHAPE_REQUIRE_VALGRIND=1`).

use bodyreshape_tests::clip;
use bodyreshape_tests::host::{plugin, stat, track_plugin, Context, Depth};

fn rss_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

#[test]
fn create_destroy_cycles_do_not_grow_memory() {
    let c = clip::clip("leak", 64, 36, 1);
    let cycle = || {
        let i = plugin()
            .create(Context::Filter, Depth::F32, 4, c.rod(), false)
            .expect("createInstance");
        assert_eq!(
            i.set_string("trackFile", c.track_path.to_str().unwrap()),
            stat::OK
        );
        i.set_double("waist_girth", 5.0);
        assert!(i.is_identity(40.0, 1.0, c.window(1.0)).is_some());
        let t = track_plugin()
            .create(Context::General, Depth::F32, 4, c.rod(), false)
            .expect("createInstance");
        assert_eq!(
            t.set_string("trackFile", c.track_path.to_str().unwrap()),
            stat::OK
        );
        t.set_int("output", 1);
        assert!(t.is_identity(40.0, 1.0, c.window(1.0)).is_some());
    };
    for _ in 0..50 {
        cycle();
    }
    let before = rss_kib();
    for _ in 0..1000 {
        cycle();
    }
    let grown = rss_kib() as i64 - before as i64;
    println!("RSS growth over 1000 create/destroy cycles: {grown} KiB");
    // Under valgrind RSS holds its shadow memory and freed-block quarantine; there the leak
    // check is valgrind's own (definitely lost = 0, see README).
    let valgrind = std::env::var("LD_PRELOAD").is_ok_and(|p| p.contains("vgpreload"));
    if !valgrind {
        assert!(grown < 2048, "grew {grown} KiB");
    }
}

/// The cycles again under valgrind: no block definitely or indirectly lost. ("Possibly lost"
/// blocks are thread pools and statics allocated once.)
#[test]
fn valgrind_finds_no_leak_in_create_destroy_cycles() {
    if std::env::var("LD_PRELOAD").is_ok_and(|p| p.contains("vgpreload")) {
        return; // this is the inner run
    }
    let found = std::process::Command::new("valgrind")
        .arg("--version")
        .output();
    if found.is_err() {
        assert!(
            std::env::var("BODYRESHAPE_REQUIRE_VALGRIND").as_deref() != Ok("1"),
            "valgrind is required (BODYRESHAPE_REQUIRE_VALGRIND=1) but not installed: run .ci/setup"
        );
        println!("skipping: valgrind is not installed");
        return;
    }
    // Build the bundle here; the run under valgrind reuses it.
    let bundle = bodyreshape_tests::host::bundle_path();
    let out = std::process::Command::new("valgrind")
        .env("BODYRESHAPE_TEST_BUNDLE", bundle)
        .args([
            "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect",
            "--error-exitcode=9",
        ])
        .arg(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "create_destroy_cycles_do_not_grow_memory",
            "--test-threads=1",
        ])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    let summary: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("definitely lost:") || l.contains("indirectly lost:"))
        .collect();
    println!("{}", summary.join("\n"));
    assert!(
        out.status.success() && summary.len() == 2,
        "valgrind reports leaks or the run failed ({:?}):\n{log}",
        out.status
    );
}
