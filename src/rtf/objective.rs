//! The loss-specific training objective (docs/DESIGN.md §5): MSE of μ = A⁻¹ l against the
//! ground truth, and its gradient by one adjoint solve λ = A⁻¹ g per image.

use rayon::prelude::*;

use super::data::StageInputs;
use super::factors::{accumulate_gradient, assemble, FactorInputs, FactorLayout};
use super::solve::pcg;
use super::tree::Tree;

/// One training image during the training of a stage, with its warm starts.
pub struct ImageState {
    pub width: usize,
    pub height: usize,
    pub inputs: StageInputs,
    pub ground_truth: Vec<f32>,
    /// Leaf of every factor, per type.
    pub leaves: Vec<Vec<super::tree::LeafIndex>>,
    pub mu: Vec<f32>,
    pub lambda: Vec<f32>,
}

impl ImageState {
    pub fn new(inputs: StageInputs, ground_truth: Vec<f32>, trees: &[Tree]) -> ImageState {
        let (width, height) = (inputs.channels[0].width, inputs.channels[0].height);
        let leaves = super::tree::leaf_maps(trees, &inputs.channels);
        let n = width * height;
        ImageState {
            width,
            height,
            inputs,
            ground_truth,
            leaves,
            mu: vec![0.0; n],
            lambda: vec![0.0; n],
        }
    }

    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    pub fn factor_inputs(&self) -> FactorInputs<'_> {
        FactorInputs {
            width: self.width,
            height: self.height,
            basis_maps: &self.inputs.basis_maps,
            leaves: &self.leaves,
        }
    }
}

/// Result of one evaluation of the objective over a set of images.
pub struct Evaluation {
    /// Mean squared error over all pixels.
    pub loss: f64,
    /// ∂loss/∂params, per type (leaves × param_dim), when asked for.
    pub gradient: Option<Vec<Vec<f64>>>,
    /// Total CG iterations (forward + adjoint) and the worst single solve.
    pub cg_iterations: usize,
    pub cg_max_iterations: usize,
}

/// Images per parallel work item; partial sums are added in chunk order (determinism).
const CHUNK: usize = 2;

/// Evaluate the loss (and its gradient) at `params` (per type, leaves × param_dim).
pub fn evaluate(
    images: &mut [ImageState],
    layout: &FactorLayout,
    params: &[Vec<f32>],
    tol: f32,
    max_iterations: usize,
    want_gradient: bool,
) -> Evaluation {
    let total: usize = images.iter().map(|i| i.pixels()).sum();
    let inv_n = 1.0 / total.max(1) as f64;
    type Partial = (f64, Option<Vec<Vec<f64>>>, usize, usize);
    let partials: Vec<Partial> = images
        .par_chunks_mut(CHUNK)
        .map(|chunk| {
            let mut grad: Option<Vec<Vec<f64>>> =
                want_gradient.then(|| params.iter().map(|p| vec![0.0f64; p.len()]).collect());
            let (mut loss, mut iters, mut worst) = (0.0f64, 0usize, 0usize);
            for img in chunk.iter_mut() {
                let sys = assemble(layout, &img.factor_inputs(), params);
                let st = pcg(&sys, &sys.rhs, &mut img.mu, tol, max_iterations);
                iters += st.iterations;
                worst = worst.max(st.iterations);
                let mut g = vec![0.0f32; img.pixels()];
                for ((gi, &m), &d) in g.iter_mut().zip(&img.mu).zip(&img.ground_truth) {
                    let r = d as f64 - m as f64;
                    loss += r * r;
                    *gi = (-2.0 * r * inv_n) as f32;
                }
                if let Some(grad) = grad.as_mut() {
                    // Scale the adjoint right-hand side to O(1) so the relative tolerance and
                    // f32 storage behave; undo the scale on λ.
                    let scale = total as f32;
                    g.iter_mut().for_each(|v| *v *= scale);
                    img.lambda.iter_mut().for_each(|v| *v *= scale);
                    let st = pcg(&sys, &g, &mut img.lambda, tol, max_iterations);
                    img.lambda.iter_mut().for_each(|v| *v /= scale);
                    iters += st.iterations;
                    worst = worst.max(st.iterations);
                    accumulate_gradient(layout, &img.factor_inputs(), &img.mu, &img.lambda, grad);
                }
            }
            (loss, grad, iters, worst)
        })
        .collect();
    let mut loss = 0.0;
    let mut gradient: Option<Vec<Vec<f64>>> =
        want_gradient.then(|| params.iter().map(|p| vec![0.0f64; p.len()]).collect());
    let (mut iters, mut worst) = (0, 0);
    for (l, g, i, w) in partials {
        loss += l;
        iters += i;
        worst = worst.max(w);
        if let (Some(acc), Some(g)) = (gradient.as_mut(), g) {
            for (a, b) in acc.iter_mut().zip(g) {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
            }
        }
    }
    Evaluation {
        loss: loss * inv_n,
        gradient,
        cg_iterations: iters,
        cg_max_iterations: worst,
    }
}

/// ∂loss/∂params at the μ and λ stored in `images`, with no solve: after a growth step the
/// children of a split leaf inherit its parameters, so the system, μ and λ of the last
/// evaluation still hold and only the gradient's partition into leaves is new. Summed as
/// [`evaluate`] sums it.
pub fn gradient_at_stored_solution(
    images: &[ImageState],
    layout: &FactorLayout,
    params: &[Vec<f32>],
) -> Vec<Vec<f64>> {
    let partials: Vec<Vec<Vec<f64>>> = images
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut grad: Vec<Vec<f64>> = params.iter().map(|p| vec![0.0f64; p.len()]).collect();
            for img in chunk {
                accumulate_gradient(
                    layout,
                    &img.factor_inputs(),
                    &img.mu,
                    &img.lambda,
                    &mut grad,
                );
            }
            grad
        })
        .collect();
    let mut gradient: Vec<Vec<f64>> = params.iter().map(|p| vec![0.0f64; p.len()]).collect();
    for g in partials {
        for (a, b) in gradient.iter_mut().zip(g) {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
    }
    gradient
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plane::Plane;
    use crate::rtf::factors::project_leaf;
    use crate::rtf::tree::SplitTest;

    /// A tiny two-image problem with two leaves per type and a one-map basis.
    fn problem() -> (Vec<ImageState>, FactorLayout, Vec<Tree>) {
        let layout = FactorLayout::new(3, 1);
        let mut trees: Vec<Tree> = (0..layout.types())
            .map(|t| {
                let mut p = layout.initial_params(t, 2.0, 1e-3);
                project_leaf(&mut p, t == 0, 1e-3, 1e3);
                Tree::new(p)
            })
            .collect();
        for (t, tree) in trees.iter_mut().enumerate() {
            tree.split_leaf(
                0,
                SplitTest {
                    channel: 0,
                    o1: (t as i8 % 2, 0),
                    o2: None,
                    threshold: 2.5,
                },
            );
            // Distinct parameters per leaf so every derivative is exercised.
            let pd = tree.param_dim;
            for (i, v) in tree.params.iter_mut().enumerate() {
                *v += 0.07 * ((i * 5 + t) % 11) as f32 / 11.0
                    * if i % pd >= pd - 3 { 1.0 } else { 3.0 };
            }
            for leaf in tree.params.chunks_mut(pd) {
                project_leaf(leaf, t == 0, 1e-3, 1e3);
            }
        }
        let images = (0..2)
            .map(|k| {
                let (w, h) = (9, 7);
                let f = Plane::from_fn(w, h, |x, y| 1.0 + ((x * 3 + y * 5 + k) % 7) as f32 * 0.5);
                let gt: Vec<f32> = f.data.iter().map(|v| 0.8 * v + 0.3).collect();
                let inputs = StageInputs {
                    channels: vec![f.clone()],
                    basis_maps: vec![f],
                };
                ImageState::new(inputs, gt, &trees)
            })
            .collect();
        (images, layout, trees)
    }

    #[test]
    fn gradient_matches_central_finite_differences() {
        let (mut images, layout, trees) = problem();
        let params: Vec<Vec<f32>> = trees.iter().map(|t| t.params.clone()).collect();
        let ev = evaluate(&mut images, &layout, &params, 1e-9, 5000, true);
        let grad = ev.gradient.unwrap();
        let mut worst = 0.0f64;
        let mut checked = 0;
        for t in 0..params.len() {
            for i in 0..params[t].len() {
                let h = 1e-2f32;
                let mut plus = params.clone();
                plus[t][i] += h;
                let mut minus = params.clone();
                minus[t][i] -= h;
                // f64-accurate in the solver's f32 storage: use a wide step, the loss is
                // smooth (quadratic-over-quadratic) so the central difference is O(h²).
                let lp = evaluate(&mut images, &layout, &plus, 1e-9, 5000, false).loss;
                let lm = evaluate(&mut images, &layout, &minus, 1e-9, 5000, false).loss;
                let fd = (lp - lm) / (2.0 * h as f64);
                let an = grad[t][i];
                let err = (fd - an).abs() / (fd.abs().max(an.abs()).max(1e-3));
                worst = worst.max(err);
                checked += 1;
                assert!(err < 2e-2, "type {t} param {i}: fd {fd} vs adjoint {an}");
            }
        }
        assert!(checked > 40);
        assert!(worst < 2e-2);
    }
}
