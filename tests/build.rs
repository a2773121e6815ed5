//! `netem`: this build machine can run the link-emulation tests (root,
//! `/dev/net/tun`, `ip netns`); without it those tests are ignored with the
//! reason instead of passing silently. `shared_traces`: the mahimahi traces of
//! the shared reference data are there; `shared_lidar`: its LiDAR scans.
//! `pcl`: PCL's `pcl_cluster_extraction` is installed.
fn main() {
    println!("cargo::rustc-check-cfg=cfg(netem)");
    println!("cargo::rustc-check-cfg=cfg(shared_traces)");
    println!("cargo::rustc-check-cfg=cfg(shared_lidar)");
    println!("cargo::rustc-check-cfg=cfg(pcl)");
    println!("cargo::rustc-check-cfg=cfg(pcl_ndt)");
    println!("cargo:rerun-if-env-changed=PATH");
    println!("cargo:rerun-if-env-changed=TANDEM_PCL_CLUSTER_EXTRACTION");
    println!("cargo:rerun-if-env-changed=TANDEM_PCL_NDT3D");
    println!("cargo:rerun-if-env-changed=TANDEM_SHARED_DATA");
    let shared = std::env::var_os("TANDEM_SHARED_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from("../../shared/data"));
    if shared.join("traces/ATT-LTE-driving.up").is_file() {
        println!("cargo:rustc-cfg=shared_traces");
    }
    let lidar = shared.join("lidar");
    if let (true, Ok(abs)) = (lidar.join("kitti_000008.bin").is_file(), lidar.canonicalize()) {
        println!("cargo:rustc-cfg=shared_lidar");
        println!("cargo:rustc-env=TANDEM_SHARED_LIDAR={}", abs.display());
    }
    // PCL's tools (pcl-tools), the references of the clustering and NDT tests.
    pcl_tool(
        "pcl",
        "TANDEM_PCL_CLUSTER_EXTRACTION",
        "pcl_cluster_extraction",
        "clustering",
    );
    pcl_tool("pcl_ndt", "TANDEM_PCL_NDT3D", "pcl_ndt3d", "NDT");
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
    } else {
        let missing: Vec<&str> = [(root, "root"), (tun, "/dev/net/tun"), (netns, "ip netns")]
            .into_iter()
            .filter(|(ok, _)| !ok)
            .map(|(_, what)| what)
            .collect();
        println!(
            "cargo:warning=link-emulation tests will be skipped: this machine lacks {}",
            missing.join(", ")
        );
    }
}

/// Sets `cfg` when PCL's tool `name` is in `$env` or on the `PATH`, else
/// warns that the `what` comparison will be skipped.
fn pcl_tool(cfg: &str, env: &str, name: &str, what: &str) {
    let found = std::env::var_os(env).is_some()
        || std::env::var_os("PATH").is_some_and(|path| std::env::split_paths(&path).any(|d| d.join(name).is_file()));
    if found {
        println!("cargo:rustc-cfg={cfg}");
    } else {
        println!("cargo:warning=the PCL {what} comparison will be skipped: {name} (pcl-tools) is not installed");
    }
}
