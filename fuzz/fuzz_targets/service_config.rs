//! The service's TOML configuration: no panic on any text; an accepted configuration prints
//! (`to_toml`, as `service print-config`) to a text that parses back to the same one.
#![no_main]

use libfuzzer_sys::fuzz_target;
use service::config::ServiceConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cfg) = ServiceConfig::from_toml(text) {
        let printed = cfg.to_toml();
        let again = ServiceConfig::from_toml(&printed).expect("the printed config parses");
        assert_eq!(
            again.to_json(),
            cfg.to_json(),
            "print-config does not round-trip"
        );
    }
});
