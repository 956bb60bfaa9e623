//! The files iceoryx2 creates for a dynreg set are owner-only.
//!
//! iceoryx2 0.10 sets its own modes (files 0600 or 0400, folders 0750, whatever the umask)
//! unless its `dev_permissions` feature is on, which makes them world-writable: a crate that
//! turned it on anywhere in the build (Cargo unifies features) would fail this test. One test
//! in its own binary, so no other test of this process creates files meanwhile.

use std::collections::BTreeMap;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::time::Duration;

use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{Command, ControlOp, ControlReply, ControlRequest, JointSample};
use dynreg_runtime::Ports;
use dynreg_runtime::ports::check_shared_folder;
use iceoryx2::prelude::*;

/// Every path under `dir` with its mode.
fn walk(dir: &Path, out: &mut BTreeMap<PathBuf, u32>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if let Ok(meta) = std::fs::symlink_metadata(&path) {
            out.insert(path.clone(), meta.mode());
            if meta.is_dir() {
                walk(&path, out);
            }
        }
    }
}

fn iceoryx2_root() -> PathBuf {
    let root = *dynreg_runtime::ports::ipc_config().global.root_path();
    PathBuf::from(String::from_utf8_lossy(root.as_bytes()).into_owned())
}

fn snapshot() -> BTreeMap<PathBuf, u32> {
    let mut all = BTreeMap::new();
    walk(&iceoryx2_root(), &mut all);
    walk(Path::new("/dev/shm"), &mut all);
    all
}

/// iceoryx2's machine-wide node counter (`iox2_..._node.<version>.global_mgmt`): one per
/// installation, shared by every user's nodes, made world-writable on purpose. It holds no
/// data of a set.
fn is_global_counter(path: &Path) -> bool {
    path.to_string_lossy().ends_with(".global_mgmt")
}

#[test]
fn every_file_a_set_creates_is_owner_only() {
    let before = snapshot();
    let instance = Instance::new(&format!("perm{}", std::process::id())).unwrap();
    let a = Ports::new(instance.clone(), "a").unwrap();
    let b = Ports::new(instance, "b").unwrap();
    // Every kind of port a stage opens, connected, so the connection segments exist too.
    let publisher = a.publisher::<JointSample>(Topic::Joints).unwrap();
    let subscriber = b.subscriber::<JointSample>(Topic::Joints, 4).unwrap();
    let commands = a.publisher::<Command>(Topic::Command).unwrap();
    let polled = b.polled_subscriber::<Command>(Topic::Command, 4).unwrap();
    publisher.send(JointSample::default()).unwrap();
    commands.send(Command::default()).unwrap();
    assert_eq!(subscriber.drain(|_| {}).unwrap(), 1);
    assert_eq!(polled.drain(|_| {}).unwrap(), 1);
    let server = a.control_server(ControlService::Gate).unwrap();
    // iceoryx2 ports are not Send: the client lives entirely in its thread, with its node.
    let client_instance = a.instance().clone();
    let asking = std::thread::spawn(move || {
        let c = Ports::new(client_instance, "c").unwrap();
        let client = c.control_client(ControlService::Gate).unwrap();
        client.request(
            ControlRequest {
                op: ControlOp::Query.code(),
                ..Default::default()
            },
            Duration::from_secs(3),
        )
    });
    while !asking.is_finished() {
        server.serve(|_| ControlReply::default()).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    asking.join().unwrap().unwrap();

    let after = snapshot();
    let created: Vec<(&PathBuf, u32)> = after
        .iter()
        .filter(|(p, _)| !before.contains_key(*p))
        .map(|(p, m)| (p, *m))
        .collect();
    assert!(
        created
            .iter()
            .filter(|(p, _)| p.starts_with("/dev/shm"))
            .count()
            >= 4,
        "expected the set's shared-memory segments in /dev/shm, found {created:#?}"
    );
    let mut wrong = Vec::new();
    for (path, mode) in &created {
        let meta = std::fs::symlink_metadata(path);
        let is_dir = meta.as_ref().is_ok_and(|m| m.is_dir());
        let is_file = meta
            .as_ref()
            .is_ok_and(|m| m.is_file() || m.file_type().is_socket());
        if is_dir {
            // Folders may be listed by the group (iceoryx2: 0750), never written.
            if mode & 0o022 != 0 {
                wrong.push(format!("{:04o} {}", mode & 0o7777, path.display()));
            }
        } else if is_file && !is_global_counter(path) && mode & 0o077 != 0 {
            wrong.push(format!("{:04o} {}", mode & 0o7777, path.display()));
        }
    }
    assert!(
        wrong.is_empty(),
        "files of a set readable or writable by others:\n{}",
        wrong.join("\n")
    );
    // And the folders holding them cannot be written by anyone else.
    let folders: std::collections::BTreeSet<&Path> =
        created.iter().filter_map(|(p, _)| p.parent()).collect();
    for folder in folders {
        check_shared_folder(folder).unwrap();
    }
}

#[test]
fn a_folder_someone_else_can_write_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("dynreg-perm-{}", std::process::id()));
    let shared = dir.join("iceoryx2");
    std::fs::create_dir_all(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o750)).unwrap();
    check_shared_folder(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o777)).unwrap();
    let e = check_shared_folder(&shared).unwrap_err().to_string();
    assert!(e.contains("writable by group or others (mode 0777)"), "{e}");
    assert!(e.contains("owner-only"), "{e}");
    // Sticky, like /dev/shm: nobody can replace another's file.
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
    check_shared_folder(&shared).unwrap();
    // Missing: iceoryx2 creates it itself.
    check_shared_folder(&dir.join("missing")).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
