//! The backward pass of the sparse likelihoods: the gradient of L = −q/(2s) − … − P with
//! respect to the kernel's log-parameters and ln λ, split as ∂L/∂θ = A/s + B so that one pass
//! serves every s = σf² (σf² profiled). The streamed blocks contract ∂R_nm with G_nm; the m×m
//! part contracts ∂R_mm with G_mm (formulas in [`super`]). Everything goes through the
//! triangular factors L_m, L_B and the well-conditioned B̂⁻¹; no explicit K_m⁻¹ is formed.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_upper_triangular_in_place;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

use super::forward::{Forward, trace};
use super::{BLOCK, SparseProblem, right_solve_lower_t, sandwich_inv_t};
use crate::kernel::Kernel;
use crate::linalg;

/// What the backward pass needs from the forward pass and the small solves.
pub(super) struct Backward<'a, K> {
    pub kernel: &'a K,
    pub lambda: f64,
    /// The per-point noise ratios λᵢ (n).
    pub lam_pt: &'a [f64],
    /// Number K of noise-function weights (0: homoscedastic, the scalar-λ sums).
    pub noise_params: usize,
    pub l_m: MatRef<'a, f64>,
    pub l_b: MatRef<'a, f64>,
    pub fw: &'a Forward,
    pub beta: &'a [f64],
    pub gamma: &'a [f64],
    pub penalty: f64,
    /// Marginal β: (Γ_H = B⁻¹Ψ_H m×p, L_A p×p).
    pub marginal: Option<(MatRef<'a, f64>, MatRef<'a, f64>)>,
}

/// ∂L/∂θ = a/s + b over (η…, ln λ), and Σ Λᵢαᵢ².
pub(super) struct Gradient {
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub sum_lam_alpha2: f64,
}

/// One chunk's share of the backward sums.
struct Back {
    a: Vec<f64>,
    b: Vec<f64>,
    sum_alpha2: f64,
    sum_lam_alpha2: f64,
    sum_t2: f64,
    sum_d: f64,
    /// Σ cᵢ WᵢWᵢᵀ split into its 1/s part and the rest (FITC only; 0×0 otherwise).
    wcw_a: Mat<f64>,
    wcw_b: Mat<f64>,
    /// Heteroscedastic noise: Σᵢ (1, ψᵢ)·(∂L/∂ln λᵢ), its 1/s part and the rest (1 + K each).
    noise_a: Vec<f64>,
    noise_b: Vec<f64>,
}

/// Σᵢⱼ AᵢⱼBᵢⱼ of two matrices of one shape.
fn frobenius_dot(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    assert_eq!(
        (a.nrows(), a.ncols()),
        (b.nrows(), b.ncols()),
        "shapes differ"
    );
    (0..a.ncols())
        .map(|j| {
            a.col(j)
                .iter()
                .zip(b.col(j).iter())
                .map(|(x, y)| x * y)
                .sum::<f64>()
        })
        .sum()
}

impl SparseProblem<'_> {
    /// Adds point `row`'s ∂L/∂ln λᵢ = `ga`/s + `gb` to the (ln λ, v) sums of `bk`.
    fn add_noise_terms(&self, bk: &mut Back, row: usize, ga: f64, gb: f64) {
        let n = self.n();
        bk.noise_a[0] += ga;
        bk.noise_b[0] += gb;
        for k in 1..bk.noise_a.len() {
            let psi = self.psi[(k - 1) * n + row];
            bk.noise_a[k] += ga * psi;
            bk.noise_b[k] += gb * psi;
        }
    }

    /// The gradient of L = −q/(2s) − … − P as ∂L/∂θ = A/s + B over (η…, ln λ), and
    /// Σ Λᵢαᵢ² (see [`super`]). Each "½uᵀ∂C̃u" term (u = α with weight 1/s; for
    /// marginal β the columns tₖ of T = C̃⁻¹H L_A⁻ᵀ with weight 1, from −½ ln|HᵀC̃⁻¹H|)
    /// contributes u wᵤᵀ to G_nm and −wᵤwᵤᵀ/2 to G_mm (wᵤ = K_m⁻¹R_mn u), and for FITC −uᵢ² to cᵢ.
    pub(super) fn gradient<K: Kernel>(&self, bw: &Backward<'_, K>) -> Gradient {
        let Backward {
            kernel,
            lambda,
            lam_pt,
            noise_params,
            l_m,
            l_b,
            fw,
            beta,
            gamma,
            penalty,
            marginal,
        } = *bw;
        let n = self.n();
        let m = self.m();
        let p = self.p();
        let np = kernel.n_params();
        let pm = if marginal.is_some() { p } else { 0 };
        let bhat_inv = linalg::inverse_from_factor(l_b, Par::Seq);
        // tr(B⁻¹K_m) = tr(B̂⁻¹) with the K_m of the factorization (jitter included).
        let tr_bhat_inv = trace(bhat_inv.as_ref());
        // K_m⁻¹ − B⁻¹ = L_m⁻ᵀ (I − B̂⁻¹) L_m⁻¹.
        let i_minus = Mat::from_fn(m, m, |i, j| {
            let identity = if i == j { 1.0 } else { 0.0 };
            identity - bhat_inv[(i, j)]
        });
        let km_minus_b = sandwich_inv_t(l_m, i_minus.as_ref());
        let gamma_v = MatRef::from_column_major_slice(gamma, m, 1);
        // W_T = K_m⁻¹ R_mn C̃⁻¹ H L_A⁻ᵀ = Γ_H L_A⁻ᵀ (m×p), the wᵤ of the columns of T.
        let w_t = marginal.map(|(gamma_h, l_a)| {
            let mut wt = gamma_h.to_owned();
            right_solve_lower_t(l_a, wt.as_mut());
            wt
        });
        // VFE: G_nm = α γᵀ/s + R_blk T with T = (K_m⁻¹ − B⁻¹)/λ.
        let t_vfe = (!self.fitc).then(|| Mat::from_fn(m, m, |i, j| km_minus_b[(i, j)] / lambda));

        let parts: Vec<Back> = self
            .chunks()
            .into_par_iter()
            .map(|(lo, hi)| {
                let fitc_m = if self.fitc { m } else { 0 };
                let hetero = noise_params > 0;
                // V and U = B̂⁻¹V per block: FITC, and VFE with per-point noise (dᵢ, Qᵢᵢ).
                let vm = if self.fitc || hetero { m } else { 0 };
                let mut bk = Back {
                    a: vec![0.0; np],
                    b: vec![0.0; np],
                    sum_alpha2: 0.0,
                    sum_lam_alpha2: 0.0,
                    sum_t2: 0.0,
                    sum_d: 0.0,
                    wcw_a: Mat::zeros(fitc_m, fitc_m),
                    wcw_b: Mat::zeros(fitc_m, fitc_m),
                    noise_a: vec![0.0; 1 + noise_params],
                    noise_b: vec![0.0; 1 + noise_params],
                };
                let mut r = Mat::<f64>::zeros(BLOCK, m);
                let mut dr: Vec<Mat<f64>> = (0..np).map(|_| Mat::zeros(BLOCK, m)).collect();
                let mut ga = Mat::<f64>::zeros(BLOCK, m);
                let mut gb = Mat::<f64>::zeros(BLOCK, m);
                let mut v = Mat::<f64>::zeros(vm, BLOCK);
                let mut u = Mat::<f64>::zeros(vm, BLOCK);
                let mut cw = Mat::<f64>::zeros(fitc_m, BLOCK);
                let mut rg = Mat::<f64>::zeros(BLOCK, 1);
                let mut tt = Mat::<f64>::zeros(BLOCK, pm);
                let mut lam = vec![0.0; BLOCK];
                let mut alpha = vec![0.0; BLOCK];
                let mut gtmp = vec![0.0; BLOCK * np];
                let mut start = lo;
                while start < hi {
                    let b = BLOCK.min(hi - start);
                    let lam = &mut lam[..b];
                    let alpha = &mut alpha[..b];
                    self.block_corr_grad(
                        kernel,
                        start,
                        r.as_mut().subrows_mut(0, b),
                        &mut dr,
                        &mut gtmp,
                    );
                    let rb = r.as_ref().subrows(0, b);
                    let lam_blk = &lam_pt[start..start + b];
                    if self.fitc || hetero {
                        let mut vb = v.as_mut().subcols_mut(0, b);
                        vb.copy_from(rb.transpose());
                        self.whiten(lam_blk, l_m, vb, lam);
                    } else {
                        lam.copy_from_slice(lam_blk);
                    }
                    // α_i = (r_i − R_i γ)/Λ_i
                    let mut rgb = rg.as_mut().subrows_mut(0, b);
                    matmul(rgb.as_mut(), Accum::Replace, rb, gamma_v, 1.0, Par::Seq);
                    for i in 0..b {
                        let row = start + i;
                        let mut res = self.y[row];
                        for (k, bk) in beta.iter().enumerate() {
                            res -= self.h[(row, k)] * bk;
                        }
                        alpha[i] = (res - rgb[(i, 0)]) / lam[i];
                        bk.sum_alpha2 += alpha[i] * alpha[i];
                        bk.sum_lam_alpha2 += lam[i] * alpha[i] * alpha[i];
                    }
                    // T rows: tᵢ = L_A⁻¹ (C̃⁻¹H)ᵢᵀ, (C̃⁻¹H)ᵢ = (hᵢ − RᵢΓ_H)/Λᵢ.
                    let mut ttb = tt.as_mut().subrows_mut(0, b);
                    if let Some((gamma_h, l_a)) = marginal {
                        ttb.copy_from(self.h.subrows(start, b));
                        matmul(ttb.as_mut(), Accum::Add, rb, gamma_h, -1.0, Par::Seq);
                        for k in 0..p {
                            for i in 0..b {
                                ttb[(i, k)] /= lam[i];
                            }
                        }
                        right_solve_lower_t(l_a, ttb.as_mut());
                        bk.sum_t2 += ttb.as_ref().squared_norm_l2();
                    }
                    let mut gab = ga.as_mut().subrows_mut(0, b);
                    let mut gbb = gb.as_mut().subrows_mut(0, b);
                    for j in 0..m {
                        for i in 0..b {
                            gab[(i, j)] = alpha[i] * gamma[j];
                        }
                    }
                    if self.fitc {
                        let mut vb = v.as_mut().subcols_mut(0, b);
                        let mut ub = u.as_mut().subcols_mut(0, b);
                        // U = B̂⁻¹V, so RᵢB⁻¹Rᵢᵀ = VᵢᵀUᵢ; then Wᵀ = K_m⁻¹Rᵀ = L_m⁻ᵀV (into v)
                        // and (RB⁻¹)ᵀ = L_m⁻ᵀU (into u).
                        matmul(
                            ub.as_mut(),
                            Accum::Replace,
                            bhat_inv.as_ref(),
                            vb.as_ref(),
                            1.0,
                            Par::Seq,
                        );
                        let mut ca = vec![0.0; b];
                        let mut cb = vec![0.0; b];
                        for i in 0..b {
                            let rbr: f64 = vb
                                .as_ref()
                                .col(i)
                                .iter()
                                .zip(ub.as_ref().col(i).iter())
                                .map(|(x, y)| x * y)
                                .sum();
                            let d = 1.0 / lam[i] - rbr / (lam[i] * lam[i]);
                            bk.sum_d += d;
                            let t2: f64 = (0..pm).map(|k| ttb[(i, k)] * ttb[(i, k)]).sum();
                            ca[i] = -alpha[i] * alpha[i];
                            cb[i] = d - t2;
                            if hetero {
                                let li = lam_blk[i];
                                let ga = 0.5 * li * alpha[i] * alpha[i];
                                let gb = 0.5 * li * (t2 - d);
                                self.add_noise_terms(&mut bk, start + i, ga, gb);
                            }
                        }
                        solve_upper_triangular_in_place(l_m.transpose(), vb.as_mut(), Par::Seq);
                        solve_upper_triangular_in_place(l_m.transpose(), ub.as_mut(), Par::Seq);
                        for j in 0..m {
                            for i in 0..b {
                                let wij = vb[(j, i)];
                                gbb[(i, j)] = -ub[(j, i)] / lam[i] + cb[i] * wij;
                                gab[(i, j)] += ca[i] * wij;
                            }
                        }
                        // Σ cᵢ WᵢWᵢᵀ += Wᵀ diag(c) W, for both parts of c
                        for (c, acc) in [(&ca, &mut bk.wcw_a), (&cb, &mut bk.wcw_b)] {
                            let mut cwb = cw.as_mut().subcols_mut(0, b);
                            for i in 0..b {
                                for j in 0..m {
                                    cwb[(j, i)] = vb[(j, i)] * c[i];
                                }
                            }
                            matmul(
                                acc.as_mut(),
                                Accum::Add,
                                vb.as_ref(),
                                cwb.as_ref().transpose(),
                                1.0,
                                Par::Seq,
                            );
                        }
                    } else {
                        let t = t_vfe.as_ref().expect("VFE");
                        matmul(gbb.as_mut(), Accum::Replace, rb, t.as_ref(), 1.0, Par::Seq);
                        if hetero {
                            // rows scaled by λ/λᵢ; per-point dᵢ = 1/λᵢ − VᵢᵀB̂⁻¹Vᵢ/λᵢ² and
                            // Qᵢᵢ = ‖Vᵢ‖² for ∂L/∂ln λᵢ.
                            let vb = v.as_ref().subcols(0, b);
                            let mut ub = u.as_mut().subcols_mut(0, b);
                            matmul(
                                ub.as_mut(),
                                Accum::Replace,
                                bhat_inv.as_ref(),
                                vb,
                                1.0,
                                Par::Seq,
                            );
                            for i in 0..b {
                                let li = lam[i];
                                let sc = lambda / li;
                                gbb.as_mut().row_mut(i).iter_mut().for_each(|x| *x *= sc);
                                let (mut rbr, mut q) = (0.0, 0.0);
                                for (x, y) in vb.col(i).iter().zip(ub.as_ref().col(i).iter()) {
                                    rbr += x * y;
                                    q += x * x;
                                }
                                let d = 1.0 / li - rbr / (li * li);
                                let t2: f64 = (0..pm).map(|k| ttb[(i, k)] * ttb[(i, k)]).sum();
                                let ga = 0.5 * li * alpha[i] * alpha[i];
                                let gb = 0.5 * li * (t2 - d) + (1.0 - q) / (2.0 * li);
                                self.add_noise_terms(&mut bk, start + i, ga, gb);
                            }
                        }
                    }
                    if let Some(wt) = &w_t {
                        // Σₖ tₖ wₖᵀ
                        matmul(
                            gbb.as_mut(),
                            Accum::Add,
                            ttb.as_ref(),
                            wt.as_ref().transpose(),
                            1.0,
                            Par::Seq,
                        );
                    }
                    for (k, drk) in dr.iter().enumerate() {
                        let drk = drk.as_ref().subrows(0, b);
                        bk.a[k] += frobenius_dot(gab.as_ref(), drk);
                        bk.b[k] += frobenius_dot(gbb.as_ref(), drk);
                    }
                    start += b;
                }
                bk
            })
            .collect();
        let mut a = vec![0.0; np + 1];
        let mut bsum = vec![0.0; np + 1];
        let mut noise_a = vec![0.0; 1 + noise_params];
        let mut noise_b = vec![0.0; 1 + noise_params];
        let (mut sum_alpha2, mut sum_lam_alpha2, mut sum_t2, mut sum_d) = (0.0, 0.0, 0.0, 0.0);
        let mut wcw_a = Mat::<f64>::zeros(m, m);
        let mut wcw_b = Mat::<f64>::zeros(m, m);
        for bk in parts {
            for k in 0..np {
                a[k] += bk.a[k];
                bsum[k] += bk.b[k];
            }
            sum_alpha2 += bk.sum_alpha2;
            sum_lam_alpha2 += bk.sum_lam_alpha2;
            sum_t2 += bk.sum_t2;
            sum_d += bk.sum_d;
            for (acc, x) in noise_a.iter_mut().zip(&bk.noise_a) {
                *acc += x;
            }
            for (acc, x) in noise_b.iter_mut().zip(&bk.noise_b) {
                *acc += x;
            }
            if self.fitc {
                wcw_a += &bk.wcw_a;
                wcw_b += &bk.wcw_b;
            }
        }
        if !self.fitc {
            // Σ WᵢWᵢᵀ/λ = K_m⁻¹ Φ K_m⁻¹ = L_m⁻ᵀ (B̂ − I) L_m⁻¹; λ Σ dᵢ = n − m + tr(B̂⁻¹).
            wcw_b = sandwich_inv_t(l_m, fw.aat.as_ref());
            sum_d = (n as f64 - m as f64 + tr_bhat_inv) / lambda;
        }
        // G_mm (1/s part) = −γγᵀ/2 − ½ Σ cᵃᵢ WᵢWᵢᵀ;
        // G_mm (rest) = ½(K_m⁻¹ − B⁻¹) − ½ Σ cᵇᵢ WᵢWᵢᵀ − ½ W_T W_Tᵀ; contracted with ∂R_mm.
        let mut wtw = Mat::<f64>::zeros(m, m);
        if let Some(wt) = &w_t {
            matmul(
                wtw.as_mut(),
                Accum::Replace,
                wt.as_ref(),
                wt.as_ref().transpose(),
                1.0,
                Par::Seq,
            );
        }
        let mut gk = vec![0.0; np];
        for j in 0..m {
            for i in 0..m {
                let g_a = -0.5 * gamma[i] * gamma[j] - 0.5 * wcw_a[(i, j)];
                let g_b = 0.5 * km_minus_b[(i, j)] - 0.5 * wcw_b[(i, j)] - 0.5 * wtw[(i, j)];
                kernel.eval_grad(self.z.row(i), self.z.row(j), &mut gk);
                for k in 0..np {
                    a[k] += g_a * gk[k];
                    bsum[k] += g_b * gk[k];
                }
            }
        }
        if noise_params == 0 {
            a[np] = 0.5 * lambda * sum_alpha2;
            bsum[np] = 0.5 * lambda * (sum_t2 - sum_d) + penalty;
        } else {
            // per point: the penalty's share is in noise_b already
            a.truncate(np);
            bsum.truncate(np);
            a.extend(noise_a);
            bsum.extend(noise_b);
        }
        Gradient {
            a,
            b: bsum,
            sum_lam_alpha2,
        }
    }
}
