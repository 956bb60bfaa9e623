//! The digitizer model on the wire ([`DigitizerModel`]) to and from a kinematic [`Chain`].
//!
//! Acquisition publishes the model its samples are to be read with (the MicroScribe's own
//! table, read at connect, or the configured one); registration computes every target with
//! the model of the sample's session, and nothing without one.

use dynreg_kinematics::{Chain, DhRow, JointLimits};

use crate::{DhRowWire, DigitizerModel, MAX_JOINTS, ModelOrigin, Text};

/// A model that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// `n_joints` is 0 or more than the wire carries.
    #[error("digitizer model has {0} joints, expected 1 to {MAX_JOINTS}")]
    JointCount(u32),
    /// A row value is NaN or infinite, or a sign is not ±1.
    #[error("digitizer model row {row}: {what}")]
    BadRow {
        /// 1-based row.
        row: usize,
        /// What is wrong.
        what: &'static str,
    },
    /// `model_id` does not match the rows (a garbled or hand-made message).
    #[error("digitizer model id {claimed:#018x} does not match its rows ({computed:#018x})")]
    IdMismatch {
        /// The id the message carries.
        claimed: u64,
        /// The id of its rows.
        computed: u64,
    },
    /// The chain could not be built from the rows.
    #[error("digitizer model: {0}")]
    Chain(String),
}

/// One kinematics row on the wire.
pub fn row_to_wire(r: &DhRow) -> DhRowWire {
    DhRowWire {
        alpha_rad: r.alpha_rad,
        a_mm: r.a_mm,
        d_mm: r.d_mm,
        theta_offset_rad: r.theta_offset_rad,
        sign: r.sign,
        beta_rad: r.beta_rad.unwrap_or(0.0),
        min_rad: r.limits.map_or(0.0, |l| l.min_rad),
        max_rad: r.limits.map_or(0.0, |l| l.max_rad),
        has_beta: u32::from(r.beta_rad.is_some()),
        has_limits: u32::from(r.limits.is_some()),
    }
}

/// The model of `chain` (at most [`MAX_JOINTS`] rows are carried), with its id computed.
/// `header` (session, source, times) is left for the publisher to fill.
pub fn model_from_chain(
    chain: &Chain,
    counts_per_rev: &[u32],
    origin: ModelOrigin,
    device: &str,
) -> DigitizerModel {
    let mut m = DigitizerModel {
        origin: origin.code(),
        device: Text::new(device),
        ..DigitizerModel::default()
    };
    let n = chain.rows().len().min(MAX_JOINTS);
    m.n_joints = n as u32;
    for (slot, row) in m.rows.iter_mut().zip(chain.rows()) {
        *slot = row_to_wire(row);
    }
    for (slot, c) in m.counts_per_rev.iter_mut().zip(counts_per_rev) {
        *slot = *c;
    }
    m.model_id = DigitizerModel::compute_id(m.rows());
    m
}

/// The chain a model describes, after checking it is whole and consistent.
pub fn chain_from_model(m: &DigitizerModel) -> Result<Chain, ModelError> {
    if m.n_joints == 0 || m.n_joints as usize > MAX_JOINTS {
        return Err(ModelError::JointCount(m.n_joints));
    }
    let computed = DigitizerModel::compute_id(m.rows());
    if computed != m.model_id {
        return Err(ModelError::IdMismatch {
            claimed: m.model_id,
            computed,
        });
    }
    let mut rows = Vec::with_capacity(m.rows().len());
    for (i, w) in m.rows().iter().enumerate() {
        let bad = |what| ModelError::BadRow { row: i + 1, what };
        let finite = [w.alpha_rad, w.a_mm, w.d_mm, w.theta_offset_rad, w.sign]
            .iter()
            .all(|v| v.is_finite());
        if !finite
            || (w.has_beta != 0 && !w.beta_rad.is_finite())
            || (w.has_limits != 0 && !(w.min_rad.is_finite() && w.max_rad.is_finite()))
        {
            return Err(bad("a value is NaN or infinite"));
        }
        if w.sign != 1.0 && w.sign != -1.0 {
            return Err(bad("sign is not +1 or -1"));
        }
        rows.push(DhRow {
            alpha_rad: w.alpha_rad,
            a_mm: w.a_mm,
            d_mm: w.d_mm,
            theta_offset_rad: w.theta_offset_rad,
            sign: w.sign,
            beta_rad: (w.has_beta != 0).then_some(w.beta_rad),
            limits: (w.has_limits != 0).then_some(JointLimits {
                min_rad: w.min_rad,
                max_rad: w.max_rad,
            }),
        });
    }
    Chain::new(rows).map_err(|e| ModelError::Chain(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn microscribe_like() -> Chain {
        let mut rows = vec![
            DhRow::from_deg_mm(0.0, 0.0, 210.0),
            DhRow::from_deg_mm(-90.0, 24.0, 0.0),
            DhRow::from_deg_mm(0.0, 260.0, 0.0),
            DhRow::from_deg_mm(-90.0, 0.0, 260.0),
            DhRow::from_deg_mm(90.0, 0.0, 0.0),
            DhRow::from_deg_mm(-90.0, 0.0, 52.0),
        ];
        rows[2].beta_rad = Some(0.3_f64.to_radians());
        rows[1].sign = -1.0;
        rows[0].limits = Some(JointLimits::from_deg(-170.0, 170.0));
        Chain::new(rows).unwrap()
    }

    #[test]
    fn a_chain_survives_the_wire() {
        let chain = microscribe_like();
        let m = model_from_chain(&chain, &[16384; 6], ModelOrigin::Arm, "MSCR G2X 1234");
        assert_eq!(m.n_joints, 6);
        assert_ne!(m.model_id, 0);
        let back = chain_from_model(&m).unwrap();
        assert_eq!(back.rows(), chain.rows());
        let q = [0.1, -0.4, 0.7, 0.2, -1.1, 0.5];
        let (a, b) = (chain.fk(&q).unwrap(), back.fk(&q).unwrap());
        let (ra, rb) = (
            dynreg_kinematics::pose::to_rows(&a),
            dynreg_kinematics::pose::to_rows(&b),
        );
        for (x, y) in ra.iter().zip(&rb) {
            assert_relative_eq!(*x, *y, epsilon = 1e-12);
        }
    }

    #[test]
    fn the_id_changes_with_the_table_but_not_with_limits() {
        let chain = microscribe_like();
        let a = model_from_chain(&chain, &[], ModelOrigin::Configured, "configured");
        let mut rows = chain.rows().to_vec();
        rows[3].d_mm += 0.01;
        let b = model_from_chain(&Chain::new(rows).unwrap(), &[], ModelOrigin::Arm, "arm");
        assert_ne!(a.model_id, b.model_id);
        let mut rows = chain.rows().to_vec();
        rows[0].limits = None;
        let c = model_from_chain(&Chain::new(rows).unwrap(), &[], ModelOrigin::Arm, "arm");
        assert_eq!(a.model_id, c.model_id, "limits are not calibration");
    }

    #[test]
    fn broken_models_are_refused_with_what_is_wrong() {
        let good = model_from_chain(&microscribe_like(), &[], ModelOrigin::Arm, "arm");
        let mut m = good;
        m.n_joints = 0;
        assert_eq!(chain_from_model(&m), Err(ModelError::JointCount(0)));
        let mut m = good;
        m.n_joints = 9;
        assert_eq!(chain_from_model(&m), Err(ModelError::JointCount(9)));
        let mut m = good;
        m.rows[2].a_mm = f64::NAN;
        m.model_id = DigitizerModel::compute_id(m.rows());
        assert!(matches!(
            chain_from_model(&m),
            Err(ModelError::BadRow { row: 3, .. })
        ));
        let mut m = good;
        m.rows[4].sign = 0.5;
        m.model_id = DigitizerModel::compute_id(m.rows());
        assert!(matches!(
            chain_from_model(&m),
            Err(ModelError::BadRow { row: 5, .. })
        ));
        let mut m = good;
        m.rows[1].d_mm = 3.0; // rows changed, id not
        assert!(matches!(
            chain_from_model(&m),
            Err(ModelError::IdMismatch { .. })
        ));
    }
}
