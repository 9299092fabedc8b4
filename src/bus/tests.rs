use super::payload::fill;
use super::*;
use crate::alarm::Rail;
use crate::wheel::WheelDefect;
use iceoryx2::service::port_factory::PortFactory;

#[test]
fn payload_layout_is_what_the_python_subscriber_declares() {
    // examples/subscriber.py mirrors these sizes; change both together.
    assert_eq!(std::mem::size_of::<AlarmPayload>(), 256);
    assert_eq!(std::mem::align_of::<AlarmPayload>(), 8);
    assert_eq!(std::mem::size_of::<StatusPayload>(), 152);
    assert_eq!(std::mem::offset_of!(AlarmPayload, route_chainage_m), 48);
    assert_eq!(std::mem::offset_of!(AlarmPayload, revision), 104);
    assert_eq!(std::mem::offset_of!(AlarmPayload, tss), 108);
    assert_eq!(std::mem::offset_of!(AlarmPayload, id), 112);
    assert_eq!(std::mem::size_of::<VehiclePayload>(), 160);
    assert_eq!(std::mem::offset_of!(VehiclePayload, axle), 56);
    assert_eq!(std::mem::offset_of!(VehiclePayload, id), 64);
}

#[test]
fn a_vehicle_alarm_reaches_a_subscriber_of_the_vehicle_service() {
    let dir = tempfile::tempdir().unwrap();
    let s = ServiceSettings {
        alarm_service: "axlewatch-test/v-alarms".into(),
        status_service: "axlewatch-test/v-status".into(),
        vehicle_service: "axlewatch-test/v-vehicle".into(),
        subscriber_buffer: 4,
        root_path: format!("{}/", dir.path().display()),
    };
    let bus = AlarmBus::open(&s).unwrap();
    let v = VehicleAlarm {
        id: "run:wheel:3L:wheel_flat".into(),
        time_utc: String::new(),
        time_s: 10.0,
        first_seen_s: 8.0,
        chainage_m: 120.0,
        axle: 3,
        rail: Rail::Left,
        defect: WheelDefect::WheelFlat,
        circumference_m: 2.639,
        order: None,
        amplitude_mps2: None,
        amplitude_mm: None,
        speed_mps: 18.0,
        impact_mps2: Some(60.0),
        coherence: 0.9,
        others_coherence: 0.05,
        confidence: 1.0,
    };
    let node = node("vehicle-subscriber", &s.root_path).unwrap();
    let sub = vehicle_service(&node, &s)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    assert_eq!(bus.publish_vehicle(&v).unwrap(), 1);
    let got = sub.receive().unwrap().expect("delivered");
    assert_eq!((got.axle, got.rail, got.defect), (3, 0, 1));
    assert_eq!(got.strength_mps2, 60.0);
    assert_eq!(text(&got.id), v.id);
}

/// Leaves the status service as a creator killed while creating it would: its static
/// record written (finished or not), no dynamic config.
fn half_create(s: &ServiceSettings, finished_record: bool) {
    use std::os::unix::fs::PermissionsExt;
    let creator = node("half-created-creator", &s.root_path).unwrap();
    let factory = status_service(&creator, s).unwrap();
    let name = service_name(&s.status_service).unwrap();
    let record = static_record(creator.config(), &name, MessagingPattern::PublishSubscribe);
    assert!(record.exists(), "no record at {}", record.display());
    unsafe {
        iceoryx2::testing::remove_dynamic_config::<ipc::Service>(
            creator.config(),
            factory.unique_service_id(),
        )
    };
    if !finished_record {
        std::fs::set_permissions(&record, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    // Killed: nothing is cleaned up.
    std::mem::forget(factory);
    std::mem::forget(creator);
}

#[test]
fn a_service_left_half_created_by_a_killed_creator_is_removed_and_created_anew() {
    for finished_record in [true, false] {
        let dir = tempfile::tempdir().unwrap();
        let s = ServiceSettings {
            alarm_service: "axlewatch-test/half-created".into(),
            status_service: "axlewatch-test/half-created-status".into(),
            vehicle_service: "axlewatch-test/half-created-vehicle".into(),
            subscriber_buffer: 4,
            root_path: format!("{}/", dir.path().display()),
        };
        half_create(&s, finished_record);
        let opener = node("half-created-opener", &s.root_path).unwrap();
        let name = service_name(&s.status_service).unwrap();
        let plain = opener
            .service_builder(&name)
            .publish_subscribe::<StatusPayload>()
            .open_or_create();
        assert!(
            plain.as_ref().is_err_and(|e| e.hangs_in_creation()),
            "finished record {finished_record}: iceoryx2 no longer hangs on such a service: {:?}",
            plain.err()
        );
        drop(plain);

        let service = status_service(&opener, &s).unwrap();
        let subscriber = service.subscriber_builder().create().unwrap();
        let publisher = service.publisher_builder().create().unwrap();
        publisher
            .send_copy(StatusPayload {
                chainage_m: 123.5,
                ..Default::default()
            })
            .unwrap();
        let got = subscriber.receive().unwrap().expect("the sample arrives");
        assert_eq!(got.chainage_m, 123.5, "finished record {finished_record}");
    }
}

#[test]
fn strings_are_cut_and_padded() {
    let mut b = [0u8; 4];
    fill(&mut b, "abcdef");
    assert_eq!(&b, b"abcd");
    assert_eq!(text(&b), "abcd");
    let mut b = [0u8; 8];
    fill(&mut b, "ab");
    assert_eq!(text(&b), "ab");
}
