//! Rotations of the ZYX Euler angles from sines and cosines already at hand
//! (an [`EulerTrig`] built with the crate's [`super::trig::sin_cos`]), for
//! the baseline controllers' 1 kHz tick: `rot_zyx` and nalgebra's
//! `UnitQuaternion::from_euler_angles` take libm's sin/cos (about 100
//! instructions per angle in callgrind, `quadsitl bench --controller
//! pid|se3`), three to six per tick. Same formulas, so the results are those
//! of libm's inputs to within the 2 ulp of [`super::trig`].

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::trig::sin_cos;
use super::EulerTrig;

/// R = Rz(ψ) Ry(θ) Rx(φ), body (FLU) → world (ENU), the paper's R_r
/// (what [`super::rot_zyx`] returns for the same sines and cosines).
#[inline]
pub fn rot_from_trig(t: &EulerTrig) -> Matrix3<f64> {
    let (sf, cf, st, ct, sp, cp) = (t.sf, t.cf, t.st, t.ct, t.sp, t.cp);
    Matrix3::new(
        cp * ct,
        cp * st * sf - sp * cf,
        cp * st * cf + sp * sf,
        sp * ct,
        sp * st * sf + cp * cf,
        sp * st * cf - cp * sf,
        -st,
        ct * sf,
        ct * cf,
    )
}

/// The unit quaternion of ZYX Euler angles (φ, θ, ψ), rad: nalgebra's
/// `from_euler_angles` formula on half-angle sines and cosines from
/// [`sin_cos`].
#[inline]
pub fn quat_zyx(euler: &Vector3<f64>) -> UnitQuaternion<f64> {
    let (sr, cr) = sin_cos(euler.x * 0.5);
    let (sp, cp) = sin_cos(euler.y * 0.5);
    let (sy, cy) = sin_cos(euler.z * 0.5);
    UnitQuaternion::new_unchecked(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_as_libm_based_rotations_to_rounding() {
        for k in 0..2000 {
            let x = k as f64 * 0.37;
            let e = Vector3::new(1.4 * x.sin(), 1.5 * (0.7 * x).cos(), 3.1 * (1.3 * x).sin());
            let r = rot_from_trig(&EulerTrig::new(&e));
            assert!((r - super::super::rot_zyx(&e)).amax() < 1e-15, "{e:?}");
            let q = quat_zyx(&e);
            let q_ref = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
            assert!((q.coords - q_ref.coords).amax() < 1e-15, "{e:?}");
        }
    }
}
