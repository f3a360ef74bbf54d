//! 1000 createInstance/destroyInstance cycles of both nodes through the real ABI must not grow the
//! process's memory. Its own test binary, so no other test allocates meanwhile. For a
//! precise check run it under valgrind (see README).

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
