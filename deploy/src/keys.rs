//! `swarm keys init DIR`: the keys of a secured deployment (CONTRACT
//! "Secured deployment", `docs/SECURITY.md`).
//!
//! One certificate authority (`ca.pem`, `ca.key`) and, for every identity
//! (`router`, `plant`, `coordinator`, `operator`, `agent-0` ..
//! `agent-{N-1}`), a certificate `NAME.pem` whose common name is the
//! identity, signed by the authority, and its private key `NAME.key`
//! (PKCS#8 PEM). Zenoh's mutual TLS accepts a peer whose certificate chains
//! to `ca.pem`; the router's access control then matches the certificate's
//! common name.
//!
//! The profile (RFC 5280 terms): ECDSA P-256 keys, signatures ECDSA with
//! SHA-256; valid from the time of `keys init` for ten calendar years. The
//! authority: basic constraints `cA` with path length 0 (it signs end
//! certificates only), key usage keyCertSign, cRLSign, digitalSignature.
//! Every identity: basic constraints `cA = FALSE`, key usage
//! digitalSignature, extended key usage clientAuth and serverAuth (every
//! process connects as a client, and routers may link to each other). The
//! router's subject alternative names are `localhost`, `127.0.0.1`, `::1`
//! and each `--host` (the names clients verify when they connect to it).
//!
//! [`generate`] builds every file in memory (no I/O; the time is passed in);
//! [`init`] writes them: each through a temporary file in DIR, synced and
//! renamed into place, mode 0600, DIR 0700, and never over an existing file
//! without `--force`.

use anyhow::{bail, Context, Result};
use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DistinguishedName, DnType,
    ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose, SanType, PKCS_ECDSA_P256_SHA256,
};
use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use swarm_net::secure::{agent_identity, COORDINATOR, OPERATOR, PLANT, ROUTER};
use time::OffsetDateTime;

/// The common name of the authority's own certificate (not an identity:
/// the access control names no subject by it).
pub const CA_COMMON_NAME: &str = "swarm certificate authority";

/// Agents with a certificate when `--agents` is not given.
pub const DEFAULT_AGENTS: u32 = 16;

/// The router's subject alternative names before any `--host`.
pub const ROUTER_DEFAULT_SANS: [&str; 3] = ["localhost", "127.0.0.1", "::1"];

/// Years from `not_before` to `not_after`.
pub const VALIDITY_YEARS: i32 = 10;

/// Mode of every key and certificate file.
pub const FILE_MODE: u32 = 0o600;
/// Mode of the key directory.
pub const DIR_MODE: u32 = 0o700;

/// Every identity of a key directory for `agents` agents, in the order the
/// files are written: `router`, `plant`, `coordinator`, `operator`,
/// `agent-0` .. `agent-{agents-1}`.
pub fn identities(agents: u32) -> Vec<String> {
    [ROUTER, PLANT, COORDINATOR, OPERATOR]
        .iter()
        .map(|s| s.to_string())
        .chain((0..agents).map(agent_identity))
        .collect()
}

/// `swarm keys ...`.
#[derive(clap::Subcommand, Debug)]
pub enum KeysCmd {
    /// Create the keys of a secured deployment in DIR: a certificate
    /// authority (ca.pem, ca.key) and, for each identity (router, plant,
    /// coordinator, operator, agent-0 .. agent-{N-1}), NAME.pem (common name
    /// NAME, signed by the authority) and NAME.key. Use them with
    /// `swarm up --secure DIR` (or `swarm demo --secure DIR`) and
    /// `--secure DIR` on every operator command.
    Init(InitArgs),
}

#[derive(clap::Args, Debug, Clone)]
pub struct InitArgs {
    /// The key directory (created with mode 0700 if missing).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Agents with a certificate (agent-0 .. agent-{N-1}); at least the
    /// number of agents the secured runs will start.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_AGENTS)]
    pub agents: u32,
    /// A further name (DNS name or IP address) clients may reach the router
    /// by, besides localhost, 127.0.0.1 and ::1 (repeatable).
    #[arg(long = "host", value_name = "NAME")]
    pub hosts: Vec<String>,
    /// Replace existing keys: everything is regenerated, with a new
    /// authority (keys issued before stop being accepted).
    #[arg(long)]
    pub force: bool,
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct KeyRequest {
    pub agents: u32,
    /// Extra router names (validated by [`generate`]).
    pub hosts: Vec<String>,
    /// Start of validity (the time of `keys init`).
    pub not_before: OffsetDateTime,
}

/// One file of a key directory, in memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyFile {
    /// File name inside DIR (`ca.pem`, `agent-3.key`, ...).
    pub name: String,
    pub contents: String,
}

/// Every file of a key directory: `ca.pem`, `ca.key`, then `NAME.pem` and
/// `NAME.key` per identity in the order of [`identities`].
pub fn generate(req: &KeyRequest) -> Result<Vec<KeyFile>> {
    let not_after = years_later(req.not_before, VALIDITY_YEARS)?;
    let router_sans = router_sans(&req.hosts)?;

    let ca_key =
        KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256).context("generating the authority's key")?;
    let mut ca_params = CertificateParams::default();
    ca_params.distinguished_name = common_name(CA_COMMON_NAME);
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca_params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    ca_params.not_before = req.not_before;
    ca_params.not_after = not_after;
    let ca_pem_key = ca_key.serialize_pem();
    let ca = CertifiedIssuer::self_signed(ca_params, ca_key)
        .context("signing the authority's certificate")?;

    let mut files = vec![
        KeyFile {
            name: "ca.pem".into(),
            contents: ca.pem(),
        },
        KeyFile {
            name: "ca.key".into(),
            contents: ca_pem_key,
        },
    ];
    for name in identities(req.agents) {
        swarm_proto::keys::validate_chunk("identity", &name)?;
        let key = KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256)
            .with_context(|| format!("generating the key of {name}"))?;
        let mut params = CertificateParams::default();
        params.distinguished_name = common_name(&name);
        params.is_ca = IsCa::ExplicitNoCa;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ClientAuth,
            ExtendedKeyUsagePurpose::ServerAuth,
        ];
        params.use_authority_key_identifier_extension = true;
        params.not_before = req.not_before;
        params.not_after = not_after;
        if name == ROUTER {
            params.subject_alt_names = router_sans.clone();
        }
        let cert = params
            .signed_by(&key, &ca)
            .with_context(|| format!("signing the certificate of {name}"))?;
        files.push(KeyFile {
            name: format!("{name}.pem"),
            contents: cert.pem(),
        });
        files.push(KeyFile {
            name: format!("{name}.key"),
            contents: key.serialize_pem(),
        });
    }
    Ok(files)
}

fn common_name(cn: &str) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, cn);
    dn
}

/// `t` moved `years` calendar years on (29 February to 28 February when
/// the target year has none).
fn years_later(t: OffsetDateTime, years: i32) -> Result<OffsetDateTime> {
    let year = t.year() + years;
    t.replace_year(year)
        .or_else(|_| (t - time::Duration::days(1)).replace_year(year))
        .with_context(|| format!("certificate validity: no date {years} years after {t}"))
}

/// The router's subject alternative names: the defaults, then every
/// `--host` not already among them (each an IP address or a DNS name).
fn router_sans(hosts: &[String]) -> Result<Vec<SanType>> {
    let mut names: Vec<&str> = ROUTER_DEFAULT_SANS.to_vec();
    for h in hosts {
        if !names.contains(&h.as_str()) {
            names.push(h);
        }
    }
    names
        .into_iter()
        .map(|n| {
            if let Ok(ip) = n.parse::<IpAddr>() {
                return Ok(SanType::IpAddress(ip));
            }
            check_dns_name(n)?;
            Ok(SanType::DnsName(n.try_into().with_context(|| {
                format!("--host {n}: not an IA5 string")
            })?))
        })
        .collect()
}

/// A DNS name as RFC 1123 §2.1 allows it in a certificate (RFC 5280
/// §4.2.1.6): dot-separated labels of 1..=63 letters, digits and `-`, not
/// starting or ending with `-`, 253 characters at most; no wildcards.
fn check_dns_name(n: &str) -> Result<()> {
    let label_ok = |l: &str| {
        !l.is_empty()
            && l.len() <= 63
            && !l.starts_with('-')
            && !l.ends_with('-')
            && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
    };
    if n.is_empty() || n.len() > 253 || !n.split('.').all(label_ok) {
        bail!(
            "--host '{n}': neither an IP address nor a DNS name (labels of letters, digits \
             and '-', separated by '.')"
        );
    }
    Ok(())
}

/// What [`init`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InitReport {
    /// Every file written, in order.
    pub written: Vec<PathBuf>,
    /// Agent files of an earlier, larger key set removed by `--force`
    /// (issued by the replaced authority).
    pub removed: Vec<PathBuf>,
}

/// Write the key directory `args.dir`, valid from `now`.
///
/// Without `force`, fails before writing anything when one of the files
/// exists (naming the first). With `force`, replaces every file, and removes
/// `agent-{id}.pem` / `.key` beyond `args.agents` (they were issued by the
/// replaced authority). Every file goes through a temporary file in DIR,
/// synced and then renamed over its name, so that a reader never sees a
/// partly written file.
pub fn init(args: &InitArgs, now: OffsetDateTime) -> Result<InitReport> {
    let dir = &args.dir;
    let names: Vec<String> = ["ca.pem", "ca.key"]
        .iter()
        .map(|s| s.to_string())
        .chain(
            identities(args.agents)
                .into_iter()
                .flat_map(|n| [format!("{n}.pem"), format!("{n}.key")]),
        )
        .collect();
    if !args.force {
        if let Some(existing) = names.iter().map(|n| dir.join(n)).find(|p| {
            // a dangling link is an existing name too
            p.symlink_metadata().is_ok()
        }) {
            bail!(
                "{} exists: refusing to overwrite keys (--force regenerates every key with a \
                 new authority)",
                existing.display()
            );
        }
    }
    let files = generate(&KeyRequest {
        agents: args.agents,
        hosts: args.hosts.clone(),
        not_before: now,
    })?;
    prepare_dir(dir)?;

    // every temporary file first, so that a failure leaves the old set whole
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::with_capacity(files.len());
    for f in &files {
        match write_temp(dir, f) {
            Ok(tmp) => staged.push((tmp, dir.join(&f.name))),
            Err(e) => {
                for (tmp, _) in &staged {
                    let _ = std::fs::remove_file(tmp);
                }
                return Err(e);
            }
        }
    }
    let mut written = Vec::with_capacity(staged.len());
    for (i, (tmp, path)) in staged.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, path) {
            for (t, _) in &staged[i..] {
                let _ = std::fs::remove_file(t);
            }
            return Err(e).with_context(|| {
                format!(
                    "renaming {} to {} ({} of {} files written)",
                    tmp.display(),
                    path.display(),
                    i,
                    staged.len()
                )
            });
        }
        written.push(path.clone());
    }
    let removed = if args.force {
        remove_stale_agents(dir, args.agents)?
    } else {
        Vec::new()
    };
    sync_dir(dir)?;
    Ok(InitReport { written, removed })
}

/// Create DIR (mode 0700) or bring an existing one to 0700.
fn prepare_dir(dir: &Path) -> Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {
            if m.permissions().mode() & 0o777 != DIR_MODE {
                std::fs::set_permissions(dir, std::fs::Permissions::from_mode(DIR_MODE))
                    .with_context(|| format!("{}: setting mode 0700", dir.display()))?;
            }
            Ok(())
        }
        Ok(_) => bail!("{} exists and is not a directory", dir.display()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("creating {}", parent.display()))?;
            }
            std::fs::DirBuilder::new()
                .mode(DIR_MODE)
                .create(dir)
                .with_context(|| format!("creating {}", dir.display()))?;
            // the umask may have taken bits the mode asked for
            std::fs::set_permissions(dir, std::fs::Permissions::from_mode(DIR_MODE))
                .with_context(|| format!("{}: setting mode 0700", dir.display()))
        }
        Err(e) => Err(e).with_context(|| format!("reading {}", dir.display())),
    }
}

/// Write `f` to a new temporary file in `dir` (mode 0600, synced); its path.
fn write_temp(dir: &Path, f: &KeyFile) -> Result<PathBuf> {
    let tmp = dir.join(format!(".{}.tmp-{}", f.name, std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(FILE_MODE)
            .open(&tmp)?;
        // exactly 0600 whatever the umask
        file.set_permissions(std::fs::Permissions::from_mode(FILE_MODE))?;
        file.write_all(f.contents.as_bytes())?;
        file.sync_all()
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("writing {}", tmp.display()));
    }
    Ok(tmp)
}

/// Remove `agent-{id}.pem` / `.key` with `id >= agents` from `dir`.
fn remove_stale_agents(dir: &Path, agents: u32) -> Result<Vec<PathBuf>> {
    let mut removed = Vec::new();
    let entries = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
    for e in entries {
        let e = e.with_context(|| format!("reading {}", dir.display()))?;
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some((stem, ext)) = name.rsplit_once('.') else {
            continue;
        };
        let stale = (ext == "pem" || ext == "key")
            && stem
                .strip_prefix("agent-")
                .and_then(|n| n.parse::<u32>().ok())
                .is_some_and(|id| id >= agents && agent_identity(id) == stem);
        if stale {
            let path = e.path();
            std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
            removed.push(path);
        }
    }
    removed.sort();
    Ok(removed)
}

/// Make the renames durable.
fn sync_dir(dir: &Path) -> Result<()> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing {}", dir.display()))
}

/// `swarm keys ...`: run, and print what was written and how to use it.
pub fn main(cmd: &KeysCmd) -> Result<()> {
    match cmd {
        KeysCmd::Init(args) => {
            let now = OffsetDateTime::now_utc().replace_nanosecond(0)?;
            let report = init(args, now)?;
            for p in &report.removed {
                println!("removed {} (issued by the replaced authority)", p.display());
            }
            for p in &report.written {
                println!("wrote {}", p.display());
            }
            let until = years_later(now, VALIDITY_YEARS)?;
            println!(
                "{} identities ({} agents) valid {} .. {}; use: swarm up --secure {} (and \
                 --secure {} on every operator command)",
                identities(args.agents).len(),
                args.agents,
                now.date(),
                until.date(),
                args.dir.display(),
                args.dir.display()
            );
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rustls_pki_types::pem::PemObject;
    use rustls_pki_types::{CertificateDer, PrivateKeyDer, ServerName, UnixTime};
    use std::time::Duration;
    use webpki::{anchor_from_trusted_cert, EndEntityCert, KeyUsage};
    use x509_parser::prelude::{FromDer, GeneralName, X509Certificate};

    /// 2026-12-24 20:00:00 UTC.
    const T0_UNIX_S: i64 = 1_798_142_400;

    fn t0() -> OffsetDateTime {
        OffsetDateTime::from_unix_timestamp(T0_UNIX_S).unwrap()
    }

    /// A fresh directory under the system's temporary directory.
    fn temp_dir(tag: &str) -> PathBuf {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "swarm-keys-test-{}-{}-{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn args(dir: &Path, agents: u32, hosts: &[&str], force: bool) -> InitArgs {
        InitArgs {
            dir: dir.to_path_buf(),
            agents,
            hosts: hosts.iter().map(|s| s.to_string()).collect(),
            force,
        }
    }

    fn cert_der(dir: &Path, name: &str) -> CertificateDer<'static> {
        CertificateDer::from_pem_file(dir.join(format!("{name}.pem"))).unwrap()
    }

    fn at(unix_s: i64) -> UnixTime {
        UnixTime::since_unix_epoch(Duration::from_secs(unix_s as u64))
    }

    /// Verify `leaf` against `ca` as rustls does (signature, validity at
    /// `t`, basic constraints, extended key usage).
    fn verify(
        ca: &CertificateDer<'_>,
        leaf: &CertificateDer<'_>,
        usage: KeyUsage,
        t: UnixTime,
    ) -> Result<(), webpki::Error> {
        let anchor = anchor_from_trusted_cert(ca)?;
        let ee = EndEntityCert::try_from(leaf)?;
        ee.verify_for_usage(
            &[webpki::ring::ECDSA_P256_SHA256],
            &[anchor],
            &[],
            t,
            usage,
            None,
            None,
        )
        .map(|_| ())
    }

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn identities_are_the_contract_names_and_key_chunks() {
        let ids = identities(3);
        assert_eq!(
            ids,
            [
                "router",
                "plant",
                "coordinator",
                "operator",
                "agent-0",
                "agent-1",
                "agent-2"
            ]
        );
        for id in identities(DEFAULT_AGENTS) {
            swarm_proto::keys::validate_chunk("identity", &id).unwrap();
        }
        assert_eq!(identities(DEFAULT_AGENTS).len(), 4 + 16);
    }

    #[test]
    fn every_leaf_has_its_common_name_and_verifies_against_the_authority() {
        let dir = temp_dir("verify");
        let report = init(&args(&dir, 4, &[], false), t0()).unwrap();
        assert_eq!(report.written.len(), 2 + 2 * 8);
        let ca = cert_der(&dir, "ca");
        let (_, ca_x509) = X509Certificate::from_der(&ca).unwrap();
        assert!(ca_x509.basic_constraints().unwrap().unwrap().value.ca);
        assert!(ca_x509.key_usage().unwrap().unwrap().value.key_cert_sign());
        for name in identities(4) {
            let leaf = cert_der(&dir, &name);
            let (_, x) = X509Certificate::from_der(&leaf).unwrap();
            let cns: Vec<&str> = x
                .subject()
                .iter_common_name()
                .map(|a| a.as_str().unwrap())
                .collect();
            assert_eq!(cns, [name.as_str()], "{name}");
            assert!(!x.basic_constraints().unwrap().unwrap().value.ca, "{name}");
            let ku = x.key_usage().unwrap().unwrap().value;
            assert!(ku.digital_signature() && !ku.key_cert_sign(), "{name}");
            let eku = x.extended_key_usage().unwrap().unwrap().value;
            assert!(eku.client_auth && eku.server_auth, "{name}");
            assert_eq!(x.issuer(), ca_x509.subject(), "{name}");
            for usage in [KeyUsage::client_auth(), KeyUsage::server_auth()] {
                verify(&ca, &leaf, usage, at(T0_UNIX_S)).unwrap();
                verify(&ca, &leaf, usage, at(T0_UNIX_S + 9 * 366 * 86_400)).unwrap();
            }
            // not yet valid before `now`, expired after ten years
            assert!(verify(&ca, &leaf, KeyUsage::client_auth(), at(T0_UNIX_S - 1)).is_err());
            assert!(verify(
                &ca,
                &leaf,
                KeyUsage::client_auth(),
                at(T0_UNIX_S + 3653 * 86_400 + 1)
            )
            .is_err());
            // the key is PKCS#8 and belongs to the certificate
            let key_pem = std::fs::read_to_string(dir.join(format!("{name}.key"))).unwrap();
            assert!(matches!(
                PrivateKeyDer::from_pem_slice(key_pem.as_bytes()).unwrap(),
                PrivateKeyDer::Pkcs8(_)
            ));
            let key = KeyPair::from_pem(&key_pem).unwrap();
            assert_eq!(
                key.public_key_raw(),
                &*x.public_key().subject_public_key.data,
                "{name}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_leaf_of_another_authority_does_not_verify() {
        let a = generate(&KeyRequest {
            agents: 1,
            hosts: vec![],
            not_before: t0(),
        })
        .unwrap();
        let b = generate(&KeyRequest {
            agents: 1,
            hosts: vec![],
            not_before: t0(),
        })
        .unwrap();
        let pem = |files: &[KeyFile], name: &str| {
            let f = files.iter().find(|f| f.name == name).unwrap();
            CertificateDer::from_pem_slice(f.contents.as_bytes()).unwrap()
        };
        let ca_a = pem(&a, "ca.pem");
        verify(
            &ca_a,
            &pem(&a, "agent-0.pem"),
            KeyUsage::client_auth(),
            at(T0_UNIX_S),
        )
        .unwrap();
        assert!(verify(
            &ca_a,
            &pem(&b, "agent-0.pem"),
            KeyUsage::client_auth(),
            at(T0_UNIX_S)
        )
        .is_err());
        // an identity's certificate is no authority: a certificate signed by
        // the operator's key, chained through operator.pem, is refused
        let key_of = |name: &str| {
            let f = a.iter().find(|f| f.name == name).unwrap();
            KeyPair::from_pem(&f.contents).unwrap()
        };
        let mut operator = CertificateParams::default();
        operator.distinguished_name = common_name(OPERATOR);
        let operator = rcgen::Issuer::new(operator, key_of("operator.key"));
        let mut forged = CertificateParams::default();
        forged.distinguished_name = common_name("agent-9");
        forged.not_before = t0();
        forged.not_after = years_later(t0(), 1).unwrap();
        let forged = forged
            .signed_by(
                &KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256).unwrap(),
                &operator,
            )
            .unwrap();
        let anchors = [anchor_from_trusted_cert(&ca_a).unwrap()];
        let intermediates = [pem(&a, "operator.pem")];
        let ee = EndEntityCert::try_from(forged.der()).unwrap();
        let chain = ee.verify_for_usage(
            &[webpki::ring::ECDSA_P256_SHA256],
            &anchors,
            &intermediates,
            at(T0_UNIX_S),
            KeyUsage::client_auth(),
            None,
            None,
        );
        assert!(
            matches!(chain, Err(webpki::Error::EndEntityUsedAsCa)),
            "{:?}",
            chain.map(|_| ())
        );
    }

    #[test]
    fn router_names_are_loopback_and_every_host() {
        let dir = temp_dir("sans");
        init(
            &args(&dir, 1, &["base.example.org", "10.1.2.3", "fd00::7"], false),
            t0(),
        )
        .unwrap();
        let router = cert_der(&dir, "router");
        let (_, x) = X509Certificate::from_der(&router).unwrap();
        let sans: Vec<String> = x
            .subject_alternative_name()
            .unwrap()
            .unwrap()
            .value
            .general_names
            .iter()
            .map(|g| match g {
                GeneralName::DNSName(d) => d.to_string(),
                GeneralName::IPAddress(b) => match b.len() {
                    4 => IpAddr::from(<[u8; 4]>::try_from(*b).unwrap()).to_string(),
                    16 => IpAddr::from(<[u8; 16]>::try_from(*b).unwrap()).to_string(),
                    _ => panic!("bad IP SAN {b:?}"),
                },
                other => panic!("unexpected SAN {other:?}"),
            })
            .collect();
        assert_eq!(
            sans,
            [
                "localhost",
                "127.0.0.1",
                "::1",
                "base.example.org",
                "10.1.2.3",
                "fd00::7"
            ]
        );
        // as a client verifying the router checks them
        let ee = EndEntityCert::try_from(&router).unwrap();
        for n in sans {
            let name = ServerName::try_from(n.as_str()).unwrap();
            ee.verify_is_valid_for_subject_name(&name).unwrap();
        }
        let other = ServerName::try_from("10.1.2.4").unwrap();
        assert!(ee.verify_is_valid_for_subject_name(&other).is_err());
        // only the router carries names
        let plant = cert_der(&dir, "plant");
        let (_, plant) = X509Certificate::from_der(&plant).unwrap();
        assert!(plant.subject_alternative_name().unwrap().is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn hosts_are_validated_and_not_repeated() {
        for bad in [
            "",
            "-a.org",
            "a-.org",
            "a..org",
            "*.example.org",
            "a b",
            "a/b",
            "ä.org",
        ] {
            assert!(router_sans(&[bad.to_string()]).is_err(), "{bad:?}");
        }
        let long = format!("{}.org", "a".repeat(64));
        assert!(router_sans(&[long]).is_err());
        let sans = router_sans(&["localhost".into(), "::1".into(), "x-1.lan".into()]).unwrap();
        assert_eq!(sans.len(), 4);
    }

    #[test]
    fn files_are_private_and_the_directory_too() {
        let dir = temp_dir("modes");
        let report = init(&args(&dir, 2, &[], false), t0()).unwrap();
        assert_eq!(mode(&dir), 0o700);
        for p in &report.written {
            assert_eq!(mode(p), 0o600, "{}", p.display());
        }
        // nothing else is left behind (no temporary files)
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        let mut expected: Vec<String> = report
            .written
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        expected.sort();
        assert_eq!(names, expected);
        std::fs::remove_dir_all(&dir).unwrap();

        // an existing, open directory is made private
        let open = temp_dir("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o755)).unwrap();
        init(&args(&open, 1, &[], false), t0()).unwrap();
        assert_eq!(mode(&open), 0o700);
        std::fs::remove_dir_all(&open).unwrap();
    }

    fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().into_string().unwrap(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    }

    #[test]
    fn existing_keys_are_kept_without_force() {
        let dir = temp_dir("refuse");
        init(&args(&dir, 2, &[], false), t0()).unwrap();
        let before = snapshot(&dir);
        let err = init(&args(&dir, 2, &[], false), t0()).unwrap_err();
        assert!(
            err.to_string()
                .contains(&dir.join("ca.pem").display().to_string()),
            "{err:#}"
        );
        // also when only a later file exists, and with more agents asked for
        std::fs::remove_file(dir.join("ca.pem")).unwrap();
        std::fs::remove_file(dir.join("ca.key")).unwrap();
        let err = init(&args(&dir, 5, &[], false), t0()).unwrap_err();
        assert!(
            err.to_string()
                .contains(&dir.join("router.pem").display().to_string()),
            "{err:#}"
        );
        let after: Vec<_> = snapshot(&dir);
        let expected: Vec<_> = before
            .into_iter()
            .filter(|(n, _)| n != "ca.pem" && n != "ca.key")
            .collect();
        assert_eq!(after, expected, "refused init changed the directory");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn force_regenerates_everything_with_a_new_authority() {
        let dir = temp_dir("force");
        init(&args(&dir, 3, &[], false), t0()).unwrap();
        let old_ca = cert_der(&dir, "ca");
        let old_files = snapshot(&dir);
        let report = init(&args(&dir, 1, &[], true), t0()).unwrap();
        assert_eq!(
            report.removed,
            [
                dir.join("agent-1.key"),
                dir.join("agent-1.pem"),
                dir.join("agent-2.key"),
                dir.join("agent-2.pem")
            ]
        );
        let new_ca = cert_der(&dir, "ca");
        assert_ne!(old_ca, new_ca);
        let new_files = snapshot(&dir);
        assert_eq!(new_files.len(), 2 + 2 * 5);
        for (name, bytes) in &new_files {
            let old = old_files.iter().find(|(n, _)| n == name).unwrap();
            assert_ne!(&old.1, bytes, "{name} was not regenerated");
        }
        for name in identities(1) {
            let leaf = cert_der(&dir, &name);
            verify(&new_ca, &leaf, KeyUsage::client_auth(), at(T0_UNIX_S)).unwrap();
            assert!(verify(&old_ca, &leaf, KeyUsage::client_auth(), at(T0_UNIX_S)).is_err());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn validity_is_ten_calendar_years() {
        assert_eq!(
            years_later(t0(), 10).unwrap(),
            OffsetDateTime::from_unix_timestamp(T0_UNIX_S + 3653 * 86_400).unwrap()
        );
        let leap = OffsetDateTime::from_unix_timestamp(1_709_164_800).unwrap(); // 2024-02-29
        let later = years_later(leap, 10).unwrap();
        assert_eq!((later.year(), later.day()), (2034, 28));
    }
}
