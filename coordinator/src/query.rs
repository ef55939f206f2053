//! The CAPT query as a pure function of the request bytes: decode the
//! MessagePack request of CONTRACT.md, check it, solve it with
//! [`crate::capt::solve_with`] and build the reply. The Zenoh shell in
//! [`crate::service`] only moves bytes and runs this on a blocking pool.
//!
//! Every failure is a human-readable reason for the `{ error }` reply; no
//! input panics (property-tested in `tests` below).

use crate::capt::{points_from_rows, solve_with, CaptConfig, CaptError};
use swarm_proto::codec::decode_unversioned;
use swarm_proto::coordinator::{CaptReply, CaptRequest};
use swarm_proto::RejectClass;

/// Largest request payload accepted, bytes. A request of 20,000 robots and
/// as many goals is about 1 MB in MessagePack (9 bytes per f64), so this
/// leaves room for `M` well above `N` while keeping a bad client from making
/// the service allocate without bound.
pub const DEFAULT_MAX_PAYLOAD_BYTES: usize = 16 * 1024 * 1024;

/// Limits of the CAPT query.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryConfig {
    pub max_payload_bytes: usize,
    pub capt: CaptConfig,
}

impl Default for QueryConfig {
    fn default() -> Self {
        Self {
            max_payload_bytes: DEFAULT_MAX_PAYLOAD_BYTES,
            capt: CaptConfig::default(),
        }
    }
}

/// Answer one CAPT request: the reply, or the reason it was refused.
pub fn answer(bytes: &[u8], config: &QueryConfig) -> Result<CaptReply, String> {
    answer_classed(bytes, config).map_err(|(_, e)| e)
}

/// [`answer`], with the refusal's class (for the service's counters).
pub fn answer_classed(
    bytes: &[u8],
    config: &QueryConfig,
) -> Result<CaptReply, (RejectClass, String)> {
    if bytes.len() > config.max_payload_bytes {
        return Err((
            RejectClass::TooLarge,
            format!(
                "request too large: {} bytes (limit {} bytes)",
                bytes.len(),
                config.max_payload_bytes
            ),
        ));
    }
    let req: CaptRequest = decode_unversioned(bytes).map_err(|e| {
        (
            RejectClass::Malformed,
            format!(
            "malformed request (expected a MessagePack map {{starts, goals, radius, v_max?}}): {e}"
        ),
        )
    })?;
    answer_request_classed(&req, config)
}

/// The refusal class of a CAPT error.
pub fn class_of(e: &CaptError) -> RejectClass {
    match e {
        CaptError::Dimension { .. } => RejectClass::Malformed,
        CaptError::NonFinite { .. } => RejectClass::NonFinite,
        CaptError::TooLarge { .. } => RejectClass::TooLarge,
        CaptError::Internal(_) => RejectClass::Invalid,
        _ => RejectClass::OutOfRange,
    }
}

/// [`answer`] for a decoded request.
pub fn answer_request(req: &CaptRequest, config: &QueryConfig) -> Result<CaptReply, String> {
    answer_request_classed(req, config).map_err(|(_, e)| e)
}

fn answer_request_classed(
    req: &CaptRequest,
    config: &QueryConfig,
) -> Result<CaptReply, (RejectClass, String)> {
    let err = |e: CaptError| (class_of(&e), e.to_string());
    let starts = points_from_rows(&req.starts, "starts").map_err(err)?;
    let goals = points_from_rows(&req.goals, "goals").map_err(err)?;
    let t0 = std::time::Instant::now();
    let sol = solve_with(&starts, &goals, req.radius, req.v_max, &config.capt).map_err(err)?;
    Ok(CaptReply {
        assignment: sol.assignment,
        cost: sol.cost,
        duration_s: sol.duration_s,
        min_separation_m: sol.min_separation_m,
        safe: sol.safe,
        certified: sol.certificate.certified,
        solve_time_s: t0.elapsed().as_secs_f64(),
        closest_pair: sol.closest.map(|c| [c.i, c.j]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use serde::Serialize;
    use swarm_proto::encode;

    fn req(starts: Vec<Vec<f64>>, goals: Vec<Vec<f64>>, radius: f64) -> Vec<u8> {
        encode(&CaptRequest {
            starts,
            goals,
            radius,
            v_max: Some(2.0),
        })
        .unwrap()
    }

    #[test]
    fn a_valid_request_gets_the_optimal_assignment() {
        // two robots on the x axis, goals swapped in order: the optimum
        // sends each straight ahead (cost 2·1² = 2), not across (2·3² = 18).
        let bytes = req(
            vec![vec![0.0, 0.0, 1.0], vec![2.0, 0.0, 1.0]],
            vec![vec![3.0, 0.0, 1.0], vec![-1.0, 0.0, 1.0]],
            0.1,
        );
        let r = answer(&bytes, &QueryConfig::default()).unwrap();
        assert_eq!(r.assignment, vec![1, 0]);
        assert!((r.cost - 2.0).abs() < 1e-12);
        // T = 15/8 · d_max / v_max = 15/8 · 1 / 2
        assert!((r.duration_s - 15.0 / 16.0).abs() < 1e-12);
        assert!((r.min_separation_m - 2.0).abs() < 1e-12);
        // 2 m apart is above 2R = 0.2 m: no pair to name
        assert_eq!(r.closest_pair, None);
        assert!(r.safe && r.certified);
        // 5 cm apart is below 2R: the pair is named
        let close = req(
            vec![vec![0.0, 0.0, 1.0], vec![2.0, 0.0, 1.0]],
            vec![vec![1.0, 0.0, 1.0], vec![1.05, 0.0, 1.0]],
            0.1,
        );
        let r = answer(&close, &QueryConfig::default()).unwrap();
        assert!(r.min_separation_m < 0.2, "{}", r.min_separation_m);
        assert_eq!(r.closest_pair, Some([0, 1]));
    }

    #[test]
    fn two_dimensional_rows_are_points_at_zero_height() {
        let bytes = req(vec![vec![0.0, 0.0]], vec![vec![3.0, 4.0]], 0.1);
        let r = answer(&bytes, &QueryConfig::default()).unwrap();
        assert!((r.cost - 25.0).abs() < 1e-12);
    }

    /// What Python's `msgpack.packb` writes for integer coordinates and a
    /// missing `v_max`: integers where f64 are expected must decode.
    #[test]
    fn integer_coordinates_from_other_languages_decode() {
        #[derive(Serialize)]
        struct Loose {
            starts: Vec<Vec<i64>>,
            goals: Vec<Vec<i64>>,
            radius: f64,
        }
        let bytes = rmp_serde::to_vec_named(&Loose {
            starts: vec![vec![0, 0, 1]],
            goals: vec![vec![1, 0, 1]],
            radius: 0.1,
        })
        .unwrap();
        let r = answer(&bytes, &QueryConfig::default()).unwrap();
        assert_eq!(r.assignment, vec![0]);
        assert!((r.cost - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_requests_get_reasons() {
        let cfg = QueryConfig::default();
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (vec![0xc1, 0x00], "malformed"),
            (
                req(vec![vec![0.0; 3]; 2], vec![vec![1.0; 3]], 0.1),
                "at least as many goals",
            ),
            (
                req(vec![vec![f64::NAN, 0.0, 0.0]], vec![vec![1.0; 3]], 0.1),
                "non-finite",
            ),
            (req(vec![vec![0.0; 3]], vec![vec![1.0; 3]], 0.0), "radius"),
            (
                req(vec![vec![0.0; 4]], vec![vec![1.0; 3]], 0.1),
                "starts[0] has 4 coordinates",
            ),
        ];
        for (bytes, needle) in cases {
            let e = answer(&bytes, &cfg).unwrap_err();
            assert!(e.contains(needle), "'{e}' should mention '{needle}'");
        }
    }

    #[test]
    fn size_limits_are_enforced_with_a_reason() {
        let mut cfg = QueryConfig::default();
        cfg.capt.max_robots = 3;
        let bytes = req(vec![vec![0.0; 3]; 4], vec![vec![1.0; 3]; 4], 0.1);
        let e = answer(&bytes, &cfg).unwrap_err();
        assert!(e.contains("too large"), "{e}");
        cfg.max_payload_bytes = 10;
        let e = answer(&bytes, &cfg).unwrap_err();
        assert!(e.contains("bytes"), "{e}");
    }

    #[test]
    fn ten_thousand_robots_are_within_the_default_limits() {
        let cfg = QueryConfig::default();
        assert!(cfg.capt.max_robots >= 10_000);
        // 10,000 + 10,000 rows of 3 f64 in MessagePack
        let bytes = req(vec![vec![1.5; 3]; 10_000], vec![vec![0.5; 3]; 10_000], 0.1);
        assert!(bytes.len() < cfg.max_payload_bytes);
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = answer(&bytes, &QueryConfig::default());
        }
    }
}
