//! The emulated link itself, measured with UDP probes between the two
//! namespaces it creates: delay, jitter and loss as the profile says.
use std::net::UdpSocket;
use std::time::{Duration, Instant};
use tandem_tests::netem::link::{EmulatedLink, TOWER_ADDR, VEHICLE_ADDR};
use tandem_tests::netem::profile::LinkProfile;
use tandem_tests::repo_root;

/// Round trips of `n` probes vehicle → tower → vehicle, seconds (lost: None).
fn probe(link: &EmulatedLink, n: usize, timeout: Duration) -> Vec<Option<f64>> {
    let echo = link.tower.run(|| UdpSocket::bind((TOWER_ADDR, 9000)).unwrap()).unwrap();
    let client = link
        .vehicle
        .run(|| UdpSocket::bind((VEHICLE_ADDR, 0)).unwrap())
        .unwrap();
    echo.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    let server = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Ok((len, from)) = echo.recv_from(&mut buf) {
                if &buf[..len] == b"stop" {
                    break;
                }
                let _ = echo.send_to(&buf[..len], from);
            }
        }
    });
    client.set_read_timeout(Some(timeout)).unwrap();
    let mut rtts = Vec::with_capacity(n);
    for k in 0..n as u32 {
        let t = Instant::now();
        client.send_to(&k.to_be_bytes(), (TOWER_ADDR, 9000)).unwrap();
        let mut buf = [0u8; 64];
        let mut got = None;
        while t.elapsed() < timeout {
            match client.recv_from(&mut buf) {
                Ok((4, _)) if buf[..4] == k.to_be_bytes() => {
                    got = Some(t.elapsed().as_secs_f64());
                    break;
                }
                Ok(_) => continue,
                Err(_) => break,
            }
        }
        rtts.push(got);
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = client.send_to(b"stop", (TOWER_ADDR, 9000));
    server.join().unwrap();
    rtts
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn five_g_good_adds_its_delay_both_ways_and_lan_adds_none() {
    let p = LinkProfile::load(&repo_root(), "5g-good").unwrap();
    let tag = format!("{}", std::process::id() % 10000);
    let link = EmulatedLink::start(&p, &tag, 1).unwrap();
    let r = probe(&link, 200, Duration::from_millis(300));
    let got: Vec<f64> = r.iter().flatten().copied().collect();
    // 0.1 % loss each way: at most a few of 200 round trips lost.
    assert!(got.len() >= 195, "{} of 200 probes came back", got.len());
    let m = median(got.clone()) * 1000.0;
    assert!(
        (19.0..26.0).contains(&m),
        "median round trip {m:.2} ms (2 × 10 ms + jitter)"
    );
    let min = got.iter().cloned().fold(f64::MAX, f64::min) * 1000.0;
    assert!(
        min >= 14.0,
        "fastest round trip {min:.2} ms: jitter is clipped at 3σ = 3 ms each way"
    );
    let up = link.up.snapshot();
    assert!(up["delivered"].as_u64().unwrap() >= 195, "{up}");
    drop(link);
    let p = LinkProfile::load(&repo_root(), "lan").unwrap();
    let link = EmulatedLink::start(&p, &tag, 1).unwrap();
    let got: Vec<f64> = probe(&link, 100, Duration::from_millis(300))
        .into_iter()
        .flatten()
        .collect();
    assert_eq!(got.len(), 100);
    let m = median(got) * 1000.0;
    assert!(m < 5.0, "LAN median round trip {m:.2} ms");
}

#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn outages_drop_everything_while_they_last() {
    let mut p = LinkProfile::load(&repo_root(), "lan").unwrap();
    p.outages.push(tandem_tests::netem::model::Outage {
        start_s: 0.5,
        duration_s: 1.0,
        every_s: None,
    });
    let tag = format!("o{}", std::process::id() % 10000);
    let link = EmulatedLink::start(&p, &tag, 2).unwrap();
    // Probes every ≈ 5 ms (25 ms while lost) over ≈ 2.5 s: those sent
    // during the 1 s outage are lost.
    let r = probe(&link, 200, Duration::from_millis(20));
    let lost = r.iter().filter(|x| x.is_none()).count();
    assert!(lost >= 20, "only {lost} probes lost in a 1 s outage");
    assert!(link.up.snapshot()["lost_outage"].as_u64().unwrap() >= 10);
    assert!(r.last().unwrap().is_some(), "the link came back");
}
