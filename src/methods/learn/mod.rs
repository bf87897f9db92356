//! The learning core (untrusted producer, design §7 and the paper's §III, Algorithm 1):
//! neural storage functions with hand-written derivatives, per-node training of V_i (and the
//! secondary gain K_i) against the sampled dissipation loss, the convex supply-rate fit given
//! V_i (the R-update), the network-LMI projection (the Z-update) and the ADMM loop around them.
//!
//! Nothing here is trusted: whatever comes out is rationalised and proved by the interval
//! prover and replayed by the checker. What this module must be is *deterministic* (the same
//! inputs and seeds give bit-identical outputs, independently of the rayon thread count) and
//! honest about what it optimises.
//!
//! # The storage function (certificates/README.md, `"neural"`)
//!
//! V(x) = |W2 tanh(W1 x)|² + xᵀPx, W1 ∈ ℝ^{h×d}, W2 ∈ ℝ^{m×h}, P = Pᵀ ∈ ℝ^{d×d}, no biases,
//! so V(0) = 0 and ∇V(0) = 0 exactly. With s = W1x, t = tanh s, t' = 1 − t², a = W2 t,
//! g = W2ᵀa:
//!
//! - ∇V(x) = 2 W1ᵀ(t' ⊙ g) + 2Px,
//! - ∇²V(0) = 2(W1ᵀW2ᵀW2W1 + P) (tanh s = s − s³/3 + …, so V = |W2W1x|² + xᵀPx + O(|x|⁴)).
//!
//! # The Lie term and its parameter gradient (the "mixed second derivative")
//!
//! For a direction f (the field at the sample), with φ = W1 f, u = t' ⊙ φ, b = W2 u
//! (b = ∂a/∂x · f) and G = W2ᵀW2 (so g = Gt, W2ᵀb = Gu):
//!
//! ℓ = ∇V(x)·f = 2 a·b + 2 xᵀPf = 2 tᵀGu + 2 xᵀPf.
//!
//! - ∂ℓ/∂W2 = 2(b tᵀ + a uᵀ)   (ℓ = 2(W2t)·(W2u)).
//! - ∂ℓ/∂s_k = 2 t'_k ((Gu)_k − 2 t_k φ_k (Gt)_k)   (∂t_k/∂s_k = t'_k, ∂t'_k/∂s_k = −2t_k t'_k),
//!   ∂ℓ/∂φ_k = 2 t'_k (Gt)_k, and since s = W1x, φ = W1f:
//!   ∂ℓ/∂W1 = (∂ℓ/∂s) xᵀ + (∂ℓ/∂φ) fᵀ.
//! - ∂ℓ/∂P = x fᵀ + f xᵀ on symmetric P (the Frobenius gradient on Sym(d): for a symmetric
//!   direction S, dℓ = 2xᵀSf = ⟨xfᵀ + fxᵀ, S⟩).
//! - For the secondary gain (DNCL), f = f0 + B_v K x and ∂ℓ/∂f = ∇V(x), so
//!   ∂ℓ/∂K = (B_vᵀ ∇V(x)) xᵀ.
//!
//! These closed forms are tested against num-dual hyper-dual numbers (ε₁ along f in x, ε₂
//! along a parameter direction; the ε₁ε₂ part is ∂ℓ/∂θ) and against finite differences.
//!
//! # The secondary input (DNCL)
//!
//! Assumption: the field is affine in the secondary input v, F(z; v) = F(z; 0) + B_v(z) v,
//! which holds for the microgrid models (v enters the droop equations additively). A sample
//! then stores f0 = F(z; 0) and B_v = ∂F/∂v at z, and with v = K x_i,
//! F(z; K) = f0 + B_v K x_i exactly. In exact mode, a piece with drift w_p has
//! F_p = w_p f(x, 0, v) + f(x, c_p, v) − f(x, 0, v), so its B_v is w_p · ∂f/∂v (when ∂f/∂v
//! does not depend on c, as in the microgrids).
//!
//! # The linearised margin
//!
//! G(z) = zᵀQz − ∇V(x)·F(z) with x = E_x z. Near 0, ∇V(x) = 2H̃x + O(|x|³) with
//! H̃ = ∇²V(0)/2 = W1ᵀW2ᵀW2W1 + P, and F(z) = Az + O(|z|²) with A = ∂F/∂z(0)
//! (= A₀ + B_v(0) K E_x with a gain). Hence
//! ∇V·F = 2xᵀH̃Az + O(|z|³) = zᵀ(E_xᵀH̃A + AᵀH̃E_x)z + O(|z|³), so
//! G(z) = zᵀ(Q − L)z + O(|z|³), L = E_xᵀH̃A + AᵀH̃E_x, and ∇²G(0) = 2(Q − L). The prover's
//! `taylor2` leaf at the origin needs Q − L ≻ 0 (design §4); the learner asks Q − L ⪰ μI.
//! (This is `quadratic::add_dissipation`'s L(P) with P replaced by H̃.)
//!
//! # ADMM (paper eq. RZS-update)
//!
//! R_i^{k+1} = argmin_{R_i locally feasible} ‖R_i − Z_i^k + S_i^k‖_F² (per node, in parallel),
//! Z^{k+1} = argmin_{Z: −Φ(Z) − εI ⪰ 0} Σ_i ‖R_i^{k+1} − Z_i + S_i^k‖_F²,
//! S_i^{k+1} = S_i^k + R_i^{k+1} − Z_i^{k+1}, until Σ_i ‖R_i − Z_i‖_F ≤ η.
//! "Locally feasible" is: some piece matrices Q_p with R_i = Σ_p E_pᵀQ_pE_p meet the sampled
//! constraints and the linearised margin for the current V_i, K_i ([`fit_supply`]); V_i, K_i
//! themselves are retrained towards the target when the fit cannot reach it
//! ([`NodeLearner::r_step`]). Given the V_i the whole problem is convex, and
//! [`joint_fit`] solves it in one SDP (the recommended last step before rationalising).

use std::time::{Duration, Instant};

use nalgebra::{DMatrix, DVector};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::methods::sdp::{AffExpr, AffMat, Sdp, SolveOptions, SparseSym, SymMat};
use crate::sound::exact::{round_matrix_dyadic, round_symmetric_dyadic};
use crate::sound::storage::Storage;

mod admm;
mod central;
mod fit;
mod network;
#[cfg(test)]
mod tests;
mod train;

pub use admm::*;
pub use central::*;
pub use fit::*;
pub use network::*;
pub use train::*;
