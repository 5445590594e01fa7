//! `DeviceSpec` spellings, display, serde and errors.

use obvln_vlnbert::{DeviceError, DeviceSpec};

#[test]
fn parses_exactly_the_documented_spellings() {
    let p = |s: &str| s.parse::<DeviceSpec>();
    assert_eq!(p("cpu"), Ok(DeviceSpec::Flex));
    assert_eq!(p("flex"), Ok(DeviceSpec::Flex));
    assert_eq!(p("tch-cpu"), Ok(DeviceSpec::TchCpu));
    assert_eq!(p("tch-cuda"), Ok(DeviceSpec::TchCuda(0)));
    assert_eq!(p("tch-cuda:3"), Ok(DeviceSpec::TchCuda(3)));
    for bad in [
        "gpu",
        "",
        "CPU",
        "tch-cuda:",
        "tch-cuda:x",
        "tch-cuda1",
        " cpu",
    ] {
        assert!(p(bad).is_err(), "{bad:?}");
    }
    let e = p("gpu").unwrap_err().to_string();
    assert!(e.starts_with("unknown device \"gpu\"; expected cpu"), "{e}");
    assert!(e.contains("tch-cpu") && e.contains("tch-cuda:N"), "{e}");
}

#[test]
fn display_is_canonical_and_round_trips() {
    for (d, s) in [
        (DeviceSpec::Flex, "cpu"),
        (DeviceSpec::TchCpu, "tch-cpu"),
        (DeviceSpec::TchCuda(1), "tch-cuda:1"),
    ] {
        assert_eq!(d.to_string(), s);
        assert_eq!(s.parse::<DeviceSpec>(), Ok(d));
        let json = serde_json::to_string(&d).unwrap();
        assert_eq!(json, format!("\"{s}\""));
        assert_eq!(serde_json::from_str::<DeviceSpec>(&json).unwrap(), d);
    }
    assert_eq!(
        serde_json::from_str::<DeviceSpec>("\"flex\"").unwrap(),
        DeviceSpec::Flex
    );
    let e = serde_json::from_str::<DeviceSpec>("\"gpu\"").unwrap_err();
    assert!(e.to_string().contains("tch-cuda:N"), "{e}");
    assert_eq!(DeviceSpec::default(), DeviceSpec::Flex);
}

#[test]
fn devices_build_or_say_which_feature_they_need() {
    assert!(DeviceSpec::Flex.device().is_ok());
    #[cfg(not(feature = "tch"))]
    for d in [DeviceSpec::TchCpu, DeviceSpec::TchCuda(0)] {
        match d.device() {
            Err(obvln_vlnbert::VlnBertError::Device(DeviceError::NeedsTch { spec })) => {
                assert_eq!(spec, d)
            }
            other => panic!("{other:?}"),
        }
        assert!(
            d.device()
                .unwrap_err()
                .to_string()
                .contains("`tch` feature")
        );
    }
    #[cfg(feature = "tch")]
    assert!(DeviceSpec::TchCpu.device().is_ok());
    let _ = DeviceError::Unknown { spec: "x".into() };
}
