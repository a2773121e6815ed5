//! Malformed payloads on the command and grant keys are rejected and counted,
//! and the vehicle keeps running.
use std::time::Duration;
use tandem_common::codec::{self, header};
use tandem_common::msg::{DriveCommand, GrantReply, GrantRequest};
use tandem_common::{keys, session};
use tandem_tests::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_payloads_are_rejected_and_counted() {
    let ep = Endpoints::new();
    let logs = log_dir("malformed");
    let mut veh = spawn_vehicle(&ep, "veh-m", &[], &logs).unwrap();
    let client = Client::connect(&ep).await.unwrap();
    let z = &client.session;
    // Driving its route first (localized, planning), so that "still
    // driving" below judges the garbage, not the start-up.
    let before = client
        .wait_status("veh-m", Duration::from_secs(20), |s| {
            s.state.as_ref().is_some_and(|st| st.speed_mps > 0.5)
        })
        .await
        .expect("the vehicle drives");
    let cmd_key = keys::control_cmd("veh-m").key;

    // 1. garbage bytes with the right encoding
    z.put(&cmd_key, vec![0xffu8, 0xff, 0xff, 0xff, 0x0f])
        .encoding(session::encoding::<DriveCommand>())
        .await
        .unwrap();
    // 2. a valid message with another type's encoding
    let cmd = DriveCommand {
        header: Some(header("evil", tandem_common::time::wall_ns())),
        seq: 1,
        gear: 4,
        ..Default::default()
    };
    z.put(&cmd_key, codec::encode(&cmd))
        .encoding("text/plain")
        .await
        .unwrap();
    // 3. an unsupported schema version
    let mut old = cmd.clone();
    old.header.as_mut().unwrap().schema_version = 77;
    z.put(&cmd_key, codec::encode(&old))
        .encoding(session::encoding::<DriveCommand>())
        .await
        .unwrap();
    // 4. no header
    let mut bare = cmd.clone();
    bare.header = None;
    z.put(&cmd_key, codec::encode(&bare))
        .encoding(session::encoding::<DriveCommand>())
        .await
        .unwrap();
    // 5. a well-formed forged command (no grant)
    z.put(&cmd_key, codec::encode(&cmd))
        .encoding(session::encoding::<DriveCommand>())
        .await
        .unwrap();

    // 6. a garbage grant request gets a refusal reply
    let replies = z
        .get(keys::control_grant("veh-m").key)
        .payload(vec![0x08u8, 0xff])
        .encoding(session::encoding::<GrantRequest>())
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let reply = replies
        .recv_async()
        .await
        .expect("a reply to a malformed grant request");
    let sample = reply.result().expect("an ok reply carrying a refusal");
    let r: GrantReply = codec::decode(
        &sample.payload().to_bytes(),
        Some(&session::encoding_str(sample.encoding())),
    )
    .unwrap();
    assert!(!r.granted && r.reason.starts_with("malformed"), "{r:?}");
    // 7. an empty grant request
    let replies = z
        .get(keys::control_grant("veh-m").key)
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let _ = replies.recv_async().await.expect("a reply to an empty grant request");

    let s = client
        .wait_status("veh-m", Duration::from_secs(5), |s| {
            decode_errors(s, "control/cmd:malformed") >= 1
                && decode_errors(s, "control/cmd:wrong_encoding") >= 1
                && decode_errors(s, "control/cmd:unsupported_schema") >= 1
                && decode_errors(s, "control/cmd:missing_header") >= 1
                && rejected(s, "no_grant") > rejected(&before, "no_grant")
                && decode_errors(s, "control/grant:malformed") >= 2
        })
        .await
        .expect("every malformed input counted by reason");
    assert_eq!(s.diagnostics.as_ref().unwrap().commands_applied, 0);
    // Still running and still driving its route.
    let p0 = s.state.unwrap().route_progress_m;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s2 = client.status("veh-m").await.expect("vehicle still answers");
    assert!(s2.state.unwrap().route_progress_m > p0, "still driving");
    assert!(veh.try_wait().is_none(), "vehicle process alive");
}
