//! `netem`: this build machine can run the link-emulation tests (root,
//! `/dev/net/tun`, `ip netns`); without it those tests are ignored with the
//! reason instead of passing silently.
fn main() {
    println!("cargo::rustc-check-cfg=cfg(netem)");
    let root = std::process::Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    let tun = std::path::Path::new("/dev/net/tun").exists();
    let netns = std::process::Command::new("ip")
        .args(["netns", "list"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if root && tun && netns {
        println!("cargo:rustc-cfg=netem");
    }
}
