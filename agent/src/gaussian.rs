//! Diagonal Gaussians, the distributions of the generative model (Eq. 16) and of the
//! recognition network, with the closed-form KL divergence and the reparameterized sample of
//! Eq. 19.

use tch::{Kind, Tensor};

/// N(mean, diag(exp(logvar))), batched over every leading dimension; the last dimension is
/// the event dimension.
#[derive(Debug)]
pub struct DiagGaussian {
    /// Means.
    pub mean: Tensor,
    /// Log-variances.
    pub logvar: Tensor,
}

impl DiagGaussian {
    /// Splits a network output `[..., 2d]` into mean `[..., d]` and log-variance `[..., d]`,
    /// clamping the log-variance to [−bound, bound].
    pub fn from_output(output: &Tensor, bound: f64) -> DiagGaussian {
        let parts = output.chunk(2, -1);
        DiagGaussian {
            mean: parts[0].shallow_clone(),
            logvar: parts[1].clamp(-bound, bound),
        }
    }

    /// N(0, I) shaped like `like`.
    pub fn standard_like(like: &Tensor) -> DiagGaussian {
        DiagGaussian {
            mean: like.zeros_like(),
            logvar: like.zeros_like(),
        }
    }

    /// KL(self ‖ other) in closed form, summed over the event dimension:
    /// ½ Σ [log σ_p² − log σ_q² + (σ_q² + (μ_q − μ_p)²)/σ_p² − 1].
    pub fn kl(&self, other: &DiagGaussian) -> Tensor {
        let var_ratio = (&self.logvar - &other.logvar).exp();
        let mean_term = (&self.mean - &other.mean).square() * (-&other.logvar).exp();
        ((&other.logvar - &self.logvar) + var_ratio + mean_term - 1.0).sum_dim_intlist(
            -1,
            false,
            Kind::Float,
        ) * 0.5
    }

    /// log N(x; μ, σ²), summed over the event dimension.
    pub fn log_prob(&self, x: &Tensor) -> Tensor {
        let ln_2pi = (2.0 * std::f64::consts::PI).ln();
        let z = (x - &self.mean).square() * (-&self.logvar).exp();
        ((&self.logvar + z + ln_2pi) * -0.5).sum_dim_intlist(-1, false, Kind::Float)
    }

    /// The reparameterized sample μ + σ ⊙ ϖ, ϖ ~ N(0, I) (Eq. 19): differentiable in μ and σ.
    pub fn rsample(&self) -> Tensor {
        &self.mean + (&self.logvar * 0.5).exp() * self.mean.randn_like()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(mean: &[f32], var: &[f32]) -> DiagGaussian {
        DiagGaussian {
            mean: Tensor::from_slice(mean),
            logvar: Tensor::from_slice(var).log(),
        }
    }

    #[test]
    fn kl_matches_the_closed_form_by_hand() {
        // Dimension 1: KL(N(1, 4) ‖ N(0, 1)) = ½(4 + 1 − 1 − ln 4) = 2 − ln 2.
        // Dimension 2: KL(N(0, 1) ‖ N(2, 1/4)) = ½(ln(1/4) − 0 + (1 + 4)·4 − 1) = ½(19 − ln 4).
        let q = g(&[1.0, 0.0], &[4.0, 1.0]);
        let p = g(&[0.0, 2.0], &[1.0, 0.25]);
        let expected = (2.0 - 2f64.ln()) + 0.5 * (19.0 - 4f64.ln());
        let kl = q.kl(&p).double_value(&[]);
        assert!((kl - expected).abs() < 1e-5, "{kl} vs {expected}");
        assert!(q.kl(&q).double_value(&[]).abs() < 1e-7);
        let standard = DiagGaussian::standard_like(&q.mean);
        let to_prior = q.kl(&standard).double_value(&[]);
        assert!((to_prior - (2.0 - 2f64.ln())).abs() < 1e-5);
    }

    #[test]
    fn kl_agrees_with_a_monte_carlo_estimate() {
        tch::manual_seed(7);
        let q = g(&[0.3, -1.0, 2.0], &[0.5, 2.0, 1.0]);
        let p = g(&[0.0, 0.5, 1.0], &[1.0, 1.0, 3.0]);
        let n = 200_000;
        let wide = DiagGaussian {
            mean: q.mean.unsqueeze(0).expand([n, 3], false),
            logvar: q.logvar.unsqueeze(0).expand([n, 3], false),
        };
        let x = wide.rsample();
        let p_wide = DiagGaussian {
            mean: p.mean.unsqueeze(0).expand([n, 3], false),
            logvar: p.logvar.unsqueeze(0).expand([n, 3], false),
        };
        let mc = (wide.log_prob(&x) - p_wide.log_prob(&x))
            .mean(Kind::Double)
            .double_value(&[]);
        let exact = q.kl(&p).double_value(&[]);
        assert!((mc - exact).abs() < 0.02, "MC {mc} vs closed form {exact}");
    }

    #[test]
    fn log_prob_by_hand() {
        // log N(1; 0, 4) = −½(ln 2π + ln 4 + 1/4).
        let d = g(&[0.0], &[4.0]);
        let lp = d.log_prob(&Tensor::from_slice(&[1.0f32])).double_value(&[]);
        let expected = -0.5 * ((2.0 * std::f64::consts::PI).ln() + 4f64.ln() + 0.25);
        assert!((lp - expected).abs() < 1e-6);
    }
}
