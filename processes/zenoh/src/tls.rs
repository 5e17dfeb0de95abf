//! The link's TLS: mutual (each part presents a certificate signed by the deployment's CA and
//! checks the other's), with the CA, this part's certificate and its private key from files.
//! A link with TLS speaks only `tls/HOST:PORT`; one without speaks only `tcp/HOST:PORT`, so a
//! configuration that would quietly fall back to plain TCP is refused.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

/// The certificate files of mutual TLS (`--tls-ca`, `--tls-cert`, `--tls-key`).
#[derive(Debug, Clone)]
pub struct Tls {
    /// The CA that signed both parts' certificates (PEM).
    pub ca: PathBuf,
    /// This part's certificate (PEM), presented to the other part.
    pub cert: PathBuf,
    /// Its private key (PEM); readable by its owner only.
    pub key: PathBuf,
}

impl Tls {
    /// Every file there, PEM, and the key not readable by group or others (named by flag).
    pub fn check(&self) -> Result<(), String> {
        for (flag, path, what) in [
            ("--tls-ca", &self.ca, "CERTIFICATE"),
            ("--tls-cert", &self.cert, "CERTIFICATE"),
            ("--tls-key", &self.key, "PRIVATE KEY"),
        ] {
            pem(path, what).map_err(|why| format!("{flag} {}: {why}", path.display()))?;
        }
        let mode = std::fs::metadata(&self.key)
            .map_err(|e| format!("--tls-key {}: {e}", self.key.display()))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(format!(
                "--tls-key {}: readable by others (mode {:o}): `chmod 600` it",
                self.key.display(),
                mode & 0o777
            ));
        }
        Ok(())
    }

    /// The Zenoh settings (key, JSON5 value): mutual TLS, the other part's name checked.
    pub fn settings(&self) -> Vec<(&'static str, String)> {
        let s = |p: &Path| serde_json::Value::String(p.display().to_string()).to_string();
        vec![
            ("transport/link/tls/root_ca_certificate", s(&self.ca)),
            ("transport/link/tls/listen_certificate", s(&self.cert)),
            ("transport/link/tls/listen_private_key", s(&self.key)),
            ("transport/link/tls/connect_certificate", s(&self.cert)),
            ("transport/link/tls/connect_private_key", s(&self.key)),
            ("transport/link/tls/enable_mtls", "true".into()),
            ("transport/link/tls/verify_name_on_connect", "true".into()),
        ]
    }
}

/// A PEM file holding a `what` block (`CERTIFICATE`, `PRIVATE KEY`: also `EC PRIVATE KEY`...).
fn pem(path: &Path, what: &str) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let found = text
        .lines()
        .any(|l| l.starts_with("-----BEGIN ") && l.ends_with(&format!("{what}-----")));
    if found {
        Ok(())
    } else {
        Err(format!(
            "no `-----BEGIN ...{what}-----` block: not a PEM {}",
            what.to_lowercase()
        ))
    }
}

/// Endpoints of the link's kind: `tls/` with TLS, `tcp/` without.
pub fn check_endpoints(endpoints: &[String], tls: bool, flag: &str) -> Result<(), String> {
    let want = if tls { "tls/" } else { "tcp/" };
    for e in endpoints {
        if !e.starts_with(want) {
            return Err(if tls {
                format!("{flag} {e}: with TLS the link speaks tls/HOST:PORT only")
            } else if e.starts_with("tls/") {
                format!("{flag} {e}: a tls/ endpoint needs --tls-ca, --tls-cert and --tls-key")
            } else {
                format!("{flag} {e}: expected tcp/HOST:PORT (or tls/HOST:PORT with TLS)")
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("igc-tls-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write(path: &Path, text: &str, mode: u32) {
        std::fs::write(path, text).unwrap();
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    #[test]
    fn files_are_checked_and_a_key_others_can_read_is_refused() {
        let d = dir("files");
        let cert = "-----BEGIN CERTIFICATE-----\nMIIB\n-----END CERTIFICATE-----\n";
        let key = "-----BEGIN PRIVATE KEY-----\nMIIE\n-----END PRIVATE KEY-----\n";
        write(&d.join("ca.pem"), cert, 0o644);
        write(&d.join("cert.pem"), cert, 0o644);
        write(&d.join("key.pem"), key, 0o600);
        let tls = Tls {
            ca: d.join("ca.pem"),
            cert: d.join("cert.pem"),
            key: d.join("key.pem"),
        };
        tls.check().unwrap();
        write(&d.join("key.pem"), key, 0o640);
        let e = tls.check().unwrap_err();
        assert!(e.contains("--tls-key") && e.contains("mode 640"), "{e}");
        write(&d.join("key.pem"), key, 0o600);
        let bad = Tls {
            cert: d.join("key.pem"),
            ..tls.clone()
        };
        let e = bad.check().unwrap_err();
        assert!(
            e.contains("--tls-cert") && e.contains("not a PEM certificate"),
            "{e}"
        );
        let missing = Tls {
            ca: d.join("nope.pem"),
            ..tls
        };
        let e = missing.check().unwrap_err();
        assert!(e.contains("--tls-ca") && e.contains("nope.pem"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn endpoints_must_be_of_the_links_kind() {
        let tls = vec!["tls/10.0.0.1:7447".to_string()];
        let tcp = vec!["tcp/10.0.0.1:7447".to_string()];
        check_endpoints(&tls, true, "--listen").unwrap();
        check_endpoints(&tcp, false, "--listen").unwrap();
        let e = check_endpoints(&tcp, true, "--connect").unwrap_err();
        assert!(
            e.contains("--connect tcp/10.0.0.1:7447") && e.contains("tls/"),
            "{e}"
        );
        let e = check_endpoints(&tls, false, "--listen").unwrap_err();
        assert!(e.contains("--tls-ca"), "{e}");
        let e = check_endpoints(&["udp/x:1".to_string()], false, "--listen").unwrap_err();
        assert!(e.contains("expected tcp/HOST:PORT"), "{e}");
    }
}
