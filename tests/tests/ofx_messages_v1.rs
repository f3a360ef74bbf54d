//! A host without the V2 message suite still gets the error, through the V1 message suite.
//! Own test binary: the host is configured before the plugin loads.

use bodyreshape_tests::clip;
use bodyreshape_tests::host::{plugin, stat, Context, Depth, Img};

#[test]
fn errors_reach_a_v1_only_host() {
    std::env::set_var("BODYRESHAPE_HOST_NO_V2", "1");
    let c = clip::clip("v1", 64, 36, 1);
    let i = plugin()
        .create(Context::Filter, Depth::F32, 4, c.rod(), false)
        .expect("createInstance");
    i.set_double("waist_girth", 10.0);
    i.set_string("trackFile", "/nonexistent/track.brtrack");
    let mut out = Img::new(Depth::F32, 4, c.window(1.0));
    let s = i.render(
        1.0,
        1.0,
        c.window(1.0),
        &c.image(0, Depth::F32, 4),
        None,
        &mut out,
    );
    assert_eq!(s, stat::FAILED);
    assert_eq!(
        i.persistent_message(),
        None,
        "no V2 suite, no persistent message"
    );
    let m = i.messages();
    assert!(
        m.iter().any(|m| m.contains("/nonexistent/track.brtrack")),
        "{m:?}"
    );
}
