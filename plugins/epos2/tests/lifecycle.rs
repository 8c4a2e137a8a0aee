//! The slave's life cycle is `haptix::lifecycle`'s: its start-rate range refused with the rate
//! asked for, in the plugin's one prefix, and nothing started.

use haptix::device::DeviceStatus;
use haptix::plugin::Plugin;
use haptix::{Device, ErrorKind, Slave, SlaveCommand};
use haptix_epos2::sim::SimBus;
use haptix_epos2::{Epos2Plugin, Epos2Slave, NAME, SlaveConfig, sim_params};

#[test]
fn servo_rates_outside_10_hz_to_10_khz_are_refused_with_the_rate() {
    assert_eq!(Epos2Plugin.name(), NAME);
    let cfg = SlaveConfig::palpation();
    let bus = SimBus::new(&sim_params(&cfg));
    let mut s = Epos2Slave::open(bus, "slave", cfg).unwrap();
    for (rate, says) in [
        (5.0, "epos2: servo rate must be 10 Hz to 10000 Hz, got 5 Hz"),
        (
            20_000.0,
            "epos2: servo rate must be 10 Hz to 10000 Hz, got 20000 Hz",
        ),
        (
            f64::NAN,
            "epos2: servo rate must be finite and > 0 Hz, got NaN",
        ),
    ] {
        let e = s.start(rate).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidArgument);
        assert_eq!(e.to_string(), format!("invalid argument: {says}"));
        assert_eq!(s.status(), DeviceStatus::Idle);
        assert_eq!(
            s.exchange(Some(&SlaveCommand::Hold)).unwrap_err().kind(),
            ErrorKind::NotStarted
        );
    }
    s.start(10_000.0).unwrap();
    s.exchange(Some(&SlaveCommand::Hold)).unwrap();
}
