//! DDPG's 2FC networks computed on plain `f32` slices, forward and backward (docs/agent.md
//! Sec. 3, "DDPG in Rust memory"). A network's parameters are one flat buffer in its
//! optimizer's order; [`Layout`] says where W₁, b₁, W₂ and b₂ lie in it. W₂ is torch's
//! out × in, row-major; W₁ is held transposed, in × out, so that the products read it along
//! its rows ([`Layout::to_torch`] and [`Layout::from_torch`] convert). Matrices are row-major
//! slices with a row stride, so the fields of a replayed row (S | A | R | S' | done) are used
//! where they lie, without copies.
//!
//! With x the input (B × n), z = x W₁ᵀ + b₁, h = relu(z), y = h W₂ᵀ + b₂ and g = ∂L/∂y:
//!
//!   ∂L/∂W₂ = gᵀ h,   ∂L/∂b₂ = Σ_rows g,   ∂L/∂z = (g W₂) ⊙ [h > 0],
//!   ∂L/∂W₁ = (∂L/∂z)ᵀ x,   ∂L/∂b₁ = Σ_rows ∂L/∂z,   ∂L/∂x = (∂L/∂z) W₁.
//!
//! The large products go to nalgebra's `gemm` (matrixmultiply's kernels, chosen at run time
//! for the CPU); those with a dimension of 5 or less (the output layers, the action columns)
//! are loops here, and nalgebra's own small-matrix path is never entered. The loops run inside
//! [`widest`], at the CPU's widest vector width, with the same bits at every width.

use crate::simd::widest;
use anyhow::{bail, Context, Result};
use nalgebra::{DMatrixView, DMatrixViewMut, Dyn};
use std::ops::Range;
use tch::Tensor;

/// A matrix in a slice: element (i, j) at `data[i·rs + j·cs]`.
#[derive(Debug, Clone, Copy)]
pub struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// `rows` × `cols`, row-major, row i starting at `data[i·stride]`.
    pub fn rows(data: &'a [f32], rows: usize, cols: usize, stride: usize) -> Mat<'a> {
        assert!(
            rows == 0 || data.len() >= (rows - 1) * stride + cols,
            "a {rows} × {cols} matrix of stride {stride} in {} elements",
            data.len()
        );
        Mat {
            data,
            rows,
            cols,
            rs: stride,
            cs: 1,
        }
    }

    /// The transpose, as a view of the same elements.
    pub fn t(self) -> Mat<'a> {
        Mat {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            data: self.data,
        }
    }

    /// Columns `start..start + len`.
    pub fn columns(self, start: usize, len: usize) -> Mat<'a> {
        assert!(start + len <= self.cols, "columns out of range");
        Mat {
            data: &self.data[start * self.cs..],
            cols: len,
            ..self
        }
    }

    /// Its number of rows.
    pub fn nrows(&self) -> usize {
        self.rows
    }

    fn view(&self) -> DMatrixView<'a, f32, Dyn, Dyn> {
        DMatrixView::from_slice_with_strides_generic(
            self.data,
            Dyn(self.rows),
            Dyn(self.cols),
            Dyn(self.rs),
            Dyn(self.cs),
        )
    }

    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.rs + j * self.cs]
    }

    /// Row i, where rows are contiguous.
    fn row(&self, i: usize) -> &'a [f32] {
        debug_assert_eq!(self.cs, 1);
        &self.data[i * self.rs..i * self.rs + self.cols]
    }
}

/// c ← a·b + β·c, for c row-major `a.rows` × `b.cols` with row stride `b.cols`.
pub fn gemm(a: Mat<'_>, b: Mat<'_>, beta: f32, c: &mut [f32]) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(k, b.rows, "gemm: inner dimensions");
    assert!(c.len() >= m * n, "gemm: output too small");
    if m > 5 && k > 5 && n > 5 {
        let mut out = DMatrixViewMut::from_slice_with_strides_generic(
            &mut c[..m * n],
            Dyn(m),
            Dyn(n),
            Dyn(n),
            Dyn(1),
        );
        out.gemm(1.0, &a.view(), &b.view(), beta);
        return;
    }
    for i in 0..m {
        for j in 0..n {
            let s: f32 = (0..k).map(|l| a.at(i, l) * b.at(l, j)).sum();
            let o = &mut c[i * n + j];
            *o = s + if beta == 0.0 { 0.0 } else { beta * *o };
        }
    }
}

/// Σ aᵢ bᵢ, in eight running sums (which the compiler keeps in vector registers).
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// y ← y + α x.
#[inline(always)]
fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

/// The parts of `buf` at `ranges` (which do not overlap), in the order of `ranges`.
fn parts_mut<'a, const N: usize>(
    mut buf: &'a mut [f32],
    ranges: [&Range<usize>; N],
) -> [&'a mut [f32]; N] {
    let mut order: [usize; N] = std::array::from_fn(|i| i);
    order.sort_by_key(|&i| ranges[i].start);
    let mut parts: [Option<&'a mut [f32]>; N] = std::array::from_fn(|_| None);
    let mut at = 0;
    for i in order {
        let r = ranges[i];
        assert!(r.start >= at, "overlapping parameter ranges");
        let (_, rest) = std::mem::take(&mut buf).split_at_mut(r.start - at);
        let (part, rest) = rest.split_at_mut(r.len());
        parts[i] = Some(part);
        buf = rest;
        at = r.end;
    }
    parts.map(|p| p.expect("a part for every range"))
}

/// What a first layer's pre-activation starts from ([`Layout::pre_activation`]).
#[derive(Debug, Clone, Copy)]
pub enum Base<'a> {
    /// b₁: the whole pre-activation, or the part of it from the input's first columns.
    Bias,
    /// What z already holds: the first part of a split pre-activation.
    Held,
    /// Rows given apart (a first part shared by two passes), read and not changed.
    Rows(&'a [f32]),
}

/// Where the parameters of a 2FC net (input → hidden, ReLU, → output) lie in its flat buffer:
/// the ranges of torch's parameters in its optimizer's order, with W₁ held as W₁ᵀ (input ×
/// hidden, row-major) where torch holds hidden × input.
///
/// Why W₁ᵀ: matrixmultiply packs each product's right operand along its rows. In the
/// forward product x W₁ᵀ, torch's W₁ has that operand's rows strided, and the packing
/// gathered them element by element; W₁ᵀ's rows are contiguous, and so are those of
/// ∂L/∂W₁ᵀ = xᵀ (∂L/∂z). The action columns of W₁ are rows of W₁ᵀ, read in place.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// W₁'s name among the optimizer's parameters, as in "actor.fc1.weight".
    w1_name: String,
    /// Input width n.
    pub input: usize,
    /// Hidden width.
    pub hidden: usize,
    /// Output width m.
    pub output: usize,
    w1: Range<usize>,
    b1: Range<usize>,
    w2: Range<usize>,
    b2: Range<usize>,
}

impl Layout {
    /// The layout of the net under var-store path `prefix` (as in "actor") in the buffer of
    /// `params` (an optimizer's named parameters, in its order).
    pub fn of(prefix: &str, params: &[(String, Tensor)]) -> Result<Layout> {
        let ranges = crate::optim::ranges_of(params);
        let find = |name: &str| -> Result<(Vec<i64>, Range<usize>)> {
            let full = format!("{prefix}.{name}");
            params
                .iter()
                .zip(&ranges)
                .find(|((n, _), _)| *n == full)
                .map(|((_, p), r)| (p.size(), r.clone()))
                .with_context(|| format!("no parameter `{full}`"))
        };
        let (w1s, w1) = find("fc1.weight")?;
        let (_, b1) = find("fc1.bias")?;
        let (w2s, w2) = find("fc2.weight")?;
        let (_, b2) = find("fc2.bias")?;
        let (hidden, input, output) = (w1s[0] as usize, w1s[1] as usize, w2s[0] as usize);
        if w2s[1] as usize != hidden || b1.len() != hidden || b2.len() != output {
            bail!("`{prefix}` is not a 2FC net: shapes {w1s:?} and {w2s:?}");
        }
        Ok(Layout {
            w1_name: format!("{prefix}.fc1.weight"),
            input,
            hidden,
            output,
            w1,
            b1,
            w2,
            b2,
        })
    }

    /// Parameters in all.
    pub fn len(&self) -> usize {
        [&self.w1, &self.b1, &self.w2, &self.b2]
            .iter()
            .map(|r| r.end)
            .max()
            .unwrap_or(0)
    }

    /// Whether the net has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// W₁ᵀ's rows `start..start + k` (W₁'s columns): k × hidden, row-major.
    fn w1t_rows<'a>(&self, p: &'a [f32], start: usize, k: usize) -> Mat<'a> {
        Mat::rows(self.w1_columns(p, start, k), k, self.hidden, self.hidden)
    }

    /// This buffer's parameters `ours` in torch's order (W₁ hidden × input), into `torch`.
    pub fn to_torch(&self, ours: &[f32], torch: &mut [f32]) {
        self.reorder(ours, torch, (self.input, self.hidden));
    }

    /// Torch's order of the parameters (W₁ hidden × input), `torch`, into this buffer's.
    pub fn from_torch(&self, torch: &[f32], ours: &mut [f32]) {
        self.reorder(torch, ours, (self.hidden, self.input));
    }

    /// Copies `from` into `to` with W₁'s part, `rows` × `cols` in `from`, transposed.
    fn reorder(&self, from: &[f32], to: &mut [f32], (rows, cols): (usize, usize)) {
        assert!(
            from.len() == self.len() && to.len() == self.len(),
            "a buffer of {} parameters for a net of {}",
            from.len(),
            self.len()
        );
        to.copy_from_slice(from);
        let (from, to) = (&from[self.w1.clone()], &mut to[self.w1.clone()]);
        for (i, row) in from.chunks_exact(cols).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                to[j * rows + i] = v;
            }
        }
    }

    /// Whether `name` (an optimizer's parameter name) is this net's W₁, the one parameter
    /// whose order in the buffer is not torch's.
    pub fn is_w1(&self, name: &str) -> bool {
        name == self.w1_name
    }

    /// A tensor of W₁'s shape (hidden × input) whose elements are in this buffer's order (as
    /// an optimizer's state per element is), in torch's order; [`Layout::w1_from_torch`]
    /// undoes it.
    pub fn w1_to_torch(&self, ours: &Tensor) -> Tensor {
        let (h, n) = (self.hidden as i64, self.input as i64);
        ours.reshape([n, h]).tr().contiguous()
    }

    /// W₁ (hidden × input) in torch's order, as a tensor of the same shape in this buffer's.
    /// A tensor of another shape is returned as it is, for the restore to refuse.
    pub fn w1_from_torch(&self, torch: &Tensor) -> Tensor {
        let (h, n) = (self.hidden as i64, self.input as i64);
        if torch.size() != [h, n] {
            return torch.shallow_clone();
        }
        torch.tr().contiguous().reshape([h, n])
    }

    fn w2<'a>(&self, p: &'a [f32]) -> Mat<'a> {
        Mat::rows(&p[self.w2.clone()], self.output, self.hidden, self.hidden)
    }

    /// W₁'s columns `start..start + k` as k contiguous rows of `hidden` values (W₁ᵀ's rows).
    fn w1_columns<'a>(&self, p: &'a [f32], start: usize, k: usize) -> &'a [f32] {
        assert!(start + k <= self.input, "columns out of range");
        let h = self.hidden;
        &p[self.w1.start + start * h..self.w1.start + (start + k) * h]
    }

    /// z ← base + x W₁[:, start..start + x.cols]ᵀ: the first layer's pre-activation from
    /// the input's columns that x holds (all of them, or a part that completes `base`).
    pub fn pre_activation(
        &self,
        p: &[f32],
        x: Mat<'_>,
        start: usize,
        base: Base<'_>,
        z: &mut [f32],
    ) {
        let (b, h, k) = (x.rows, self.hidden, x.cols);
        let z = &mut z[..b * h];
        if k == 2 {
            widest(
                #[inline(always)]
                || self.two_columns(p, x, start, base, z),
            );
            return;
        }
        match base {
            Base::Bias => {
                let b1 = &p[self.b1.clone()];
                z.chunks_exact_mut(h)
                    .for_each(|row| row.copy_from_slice(b1));
            }
            Base::Rows(rows) => z.copy_from_slice(&rows[..b * h]),
            Base::Held => {}
        }
        gemm(x, self.w1t_rows(p, start, k), 1.0, z);
    }

    /// [`Layout::pre_activation`] of two columns (the actions), with the base, in one pass.
    #[inline(always)]
    fn two_columns(&self, p: &[f32], x: Mat<'_>, start: usize, base: Base<'_>, z: &mut [f32]) {
        let h = self.hidden;
        let cols = self.w1_columns(p, start, 2);
        let (c0, c1) = cols.split_at(h);
        for (r, row) in z.chunks_exact_mut(h).enumerate() {
            let (x0, x1) = (x.at(r, 0), x.at(r, 1));
            let from: &[f32] = match base {
                Base::Bias => &p[self.b1.clone()],
                Base::Rows(rows) => &rows[r * h..(r + 1) * h],
                Base::Held => {
                    for ((o, &a), &c) in row.iter_mut().zip(c0).zip(c1) {
                        *o = *o + x0 * a + x1 * c;
                    }
                    continue;
                }
            };
            for (((o, &f), &a), &c) in row.iter_mut().zip(from).zip(c0).zip(c1) {
                *o = f + x0 * a + x1 * c;
            }
        }
    }

    /// h = relu(z) in place, then y = h W₂ᵀ + b₂ (B × m).
    pub fn finish(&self, p: &[f32], z_to_h: &mut [f32], rows: usize, y: &mut [f32]) {
        let (h, m) = (self.hidden, self.output);
        let (w2, b2) = (self.w2(p), &p[self.b2.clone()]);
        // Row by row, so that the dot products read a row the ReLU has just written.
        widest(
            #[inline(always)]
            || {
                for (r, hr) in z_to_h[..rows * h].chunks_exact_mut(h).enumerate() {
                    for v in hr.iter_mut() {
                        *v = v.max(0.0);
                    }
                    for o in 0..m {
                        y[r * m + o] = dot(hr, w2.row(o)) + b2[o];
                    }
                }
            },
        );
    }

    /// ∂L/∂z = (g W₂) ⊙ [h > 0] into `dz` (B × hidden), from g = ∂L/∂y: `dy` holds B rows, or
    /// one row that stands for every row.
    pub fn hidden_gradient(&self, p: &[f32], hid: &[f32], rows: usize, dy: &[f32], dz: &mut [f32]) {
        self.backward(p, hid, rows, dy, dz, None);
    }

    /// ∂L/∂z as [`Layout::hidden_gradient`] writes it, and the gradients of the parameters,
    /// written into `grad` (laid out like the parameters), from the pass on input x (all
    /// input columns) that kept `hid`, with g = ∂L/∂y in `dy`.
    pub fn gradient(
        &self,
        p: &[f32],
        x: Mat<'_>,
        hid: &[f32],
        dy: &[f32],
        dz: &mut [f32],
        grad: &mut [f32],
    ) {
        let (b, h) = (x.rows, self.hidden);
        assert_eq!(x.cols, self.input, "the whole input");
        self.backward(p, hid, b, dy, dz, Some(&mut *grad));
        // ∂L/∂W₁ᵀ = xᵀ (∂L/∂z), input × hidden: the order in which the buffer holds W₁.
        gemm(
            x.t(),
            Mat::rows(dz, b, h, h),
            0.0,
            &mut grad[self.w1.clone()],
        );
    }

    /// ∂L/∂z row by row; with `grad`, also ∂L/∂W₂ = gᵀ h, ∂L/∂b₂ = Σ g and ∂L/∂b₁ = Σ ∂L/∂z,
    /// each summed over the rows in their order as the rows go, while a row is in cache.
    fn backward(
        &self,
        p: &[f32],
        hid: &[f32],
        rows: usize,
        dy: &[f32],
        dz: &mut [f32],
        grad: Option<&mut [f32]>,
    ) {
        let (h, m) = (self.hidden, self.output);
        let w2 = self.w2(p);
        let per_row = dy.len() == rows * m;
        assert!(
            per_row || dy.len() == m,
            "dy: {} values for {rows} rows",
            dy.len()
        );
        let mut sums = grad.map(|g| parts_mut(g, [&self.w2, &self.b1, &self.b2]));
        for part in sums.iter_mut().flatten() {
            part.fill(0.0);
        }
        widest(
            #[inline(always)]
            || {
                for (r, (dzr, hr)) in dz[..rows * h]
                    .chunks_exact_mut(h)
                    .zip(hid.chunks_exact(h))
                    .enumerate()
                {
                    let g = if per_row { &dy[r * m..(r + 1) * m] } else { dy };
                    for (d, &w) in dzr.iter_mut().zip(w2.row(0)) {
                        *d = g[0] * w;
                    }
                    for (o, &go) in g.iter().enumerate().skip(1) {
                        axpy(go, w2.row(o), dzr);
                    }
                    // A select of what is there, not a conditional store, so that the loop
                    // vectorizes (a select of a product does not).
                    for (d, &hv) in dzr.iter_mut().zip(hr) {
                        *d = if hv > 0.0 { *d } else { 0.0 };
                    }
                    if let Some([w2g, b1g, b2g]) = sums.as_mut() {
                        for (o, &go) in g.iter().enumerate() {
                            axpy(go, hr, &mut w2g[o * h..(o + 1) * h]);
                        }
                        axpy(1.0, g, b2g);
                        axpy(1.0, dzr, b1g);
                    }
                }
            },
        );
    }

    /// ∂L/∂x for the input columns `start..start + k` (B × k), from `dz` = ∂L/∂z:
    /// (∂L/∂z) W₁[:, cols].
    pub fn input_gradient(
        &self,
        p: &[f32],
        dz: &[f32],
        rows: usize,
        start: usize,
        k: usize,
    ) -> Vec<f32> {
        let h = self.hidden;
        let cols = self.w1_columns(p, start, k);
        let mut out = Vec::with_capacity(rows * k);
        widest(
            #[inline(always)]
            || {
                // Loops, not an iterator's map, so that the dot products are inlined here.
                for dzr in dz[..rows * h].chunks_exact(h) {
                    for c in cols.chunks_exact(h) {
                        out.push(dot(dzr, c));
                    }
                }
            },
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::Mlp2;
    use crate::optim::{flatten, named_parameters};
    use tch::nn::{self, Module};
    use tch::{Device, Kind};

    fn values(t: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(t.contiguous().view([-1])).unwrap()
    }

    #[test]
    fn gemm_multiplies_strided_and_transposed_views_at_every_size() {
        // Sizes on both sides of the small-matrix limit, with a row stride wider than the row.
        for (m, k, n) in [(3, 4, 2), (7, 9, 11), (16, 3, 8), (128, 38, 256)] {
            let a = Tensor::randn([m, k + 3], (Kind::Float, Device::Cpu));
            let b = Tensor::randn([n, k], (Kind::Float, Device::Cpu));
            let (av, bv) = (values(&a), values(&b));
            let mut c = vec![1.0f32; (m * n) as usize];
            let x = Mat::rows(&av, m as usize, (k + 3) as usize, (k + 3) as usize)
                .columns(2, k as usize);
            gemm(
                x,
                Mat::rows(&bv, n as usize, k as usize, k as usize).t(),
                0.5,
                &mut c,
            );
            let expected = a.narrow(1, 2, k).mm(&b.tr()) + 0.5;
            let err = (Tensor::from_slice(&c).view([m, n]) - expected)
                .abs()
                .max()
                .double_value(&[]);
            assert!(err < 1e-4, "{m}×{k}×{n}: {err}");
        }
    }

    #[test]
    fn dot_sums_every_element() {
        let a: Vec<f32> = (0..19).map(|i| i as f32).collect();
        let b = vec![2.0f32; 19];
        // 2 · (0 + 1 + … + 18) = 342.
        assert_eq!(dot(&a, &b), 342.0);
    }

    /// The forward pass, the split first layer, and every gradient are autograd's, for an
    /// actor's two outputs and a critic's one, with a hidden width that is a multiple of
    /// eight (the dot products' running sums) and one that is not.
    #[test]
    fn the_passes_and_gradients_are_autograds() {
        // Inputs narrower than matrixmultiply's 16-column panels, and wider with a remainder.
        for (n, h, m) in [(9, 16, 2), (9, 16, 1), (21, 19, 2), (38, 21, 1)] {
            passes_and_gradients(n, h, m);
        }
    }

    fn passes_and_gradients(n: i64, h: i64, m: i64) {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let b = 12i64;
        let (nu, k) = (n as usize, n as usize - 2);
        let net = Mlp2::new(&(vs.root() / "q"), n, h, m);
        let params = named_parameters(&vs);
        let flat = flatten(&params);
        let l = Layout::of("q", &params).unwrap();
        assert_eq!(
            (l.input, l.hidden, l.output, l.len()),
            (nu, h as usize, m as usize, (n * h + h + h * m + m) as usize)
        );
        let torch_p = values(&flat);
        let mut p = vec![0f32; l.len()];
        l.from_torch(&torch_p, &mut p);
        let mut back = vec![0f32; l.len()];
        l.to_torch(&p, &mut back);
        assert_eq!(back, torch_p, "the orders convert both ways");
        let x = Tensor::randn([b, n], (Kind::Float, Device::Cpu));
        let xv = values(&x);
        let xm = Mat::rows(&xv, b as usize, nu, nu);
        // Whole, and as the first n − 2 columns plus the last 2.
        let (mut z, mut y) = (vec![0f32; (b * h) as usize], vec![0f32; (b * m) as usize]);
        l.pre_activation(&p, xm, 0, Base::Bias, &mut z);
        let mut z_split = vec![0f32; (b * h) as usize];
        l.pre_activation(&p, xm.columns(0, k), 0, Base::Bias, &mut z_split);
        let first = z_split.clone();
        l.pre_activation(&p, xm.columns(k, 2), k, Base::Held, &mut z_split);
        // The same second part from the first part given apart, and from b₁ at one column.
        let mut z_rows = vec![0f32; (b * h) as usize];
        l.pre_activation(&p, xm.columns(k, 2), k, Base::Rows(&first), &mut z_rows);
        assert_eq!(z_rows, z_split);
        let mut z_one = vec![0f32; (b * h) as usize];
        l.pre_activation(&p, xm.columns(0, 1), 0, Base::Bias, &mut z_one);
        // W₁ in torch's order: hidden × input.
        let w1 = &torch_p[l.w1.clone()];
        for r in 0..b as usize {
            for i in 0..h as usize {
                let expected = p[l.b1.start + i] + xv[r * nu] * w1[i * nu];
                assert!((z_one[r * h as usize + i] - expected).abs() < 1e-5);
            }
        }
        let gap = |a: &[f32], t: &Tensor| {
            (Tensor::from_slice(a).view(t.size().as_slice()) - t)
                .abs()
                .max()
                .double_value(&[])
        };
        let mut y_split = y.clone();
        l.finish(&p, &mut z_split, b as usize, &mut y_split);
        l.finish(&p, &mut z, b as usize, &mut y);
        let reference = net.forward(&x);
        assert!(gap(&y, &reference) < 1e-5 && gap(&y_split, &reference) < 1e-5);

        let g = Tensor::randn([b, m], (Kind::Float, Device::Cpu));
        let xg = x.copy().set_requires_grad(true);
        let loss = (net.forward(&xg) * &g).sum(Kind::Float);
        let mut wrt: Vec<&Tensor> = params.iter().map(|(_, t)| t).collect();
        wrt.push(&xg);
        let grads = Tensor::run_backward(&[loss], &wrt, false, false);
        let (dx_ref, dp) = grads.split_last().unwrap();
        let dp_ref = Tensor::cat(&dp.iter().map(|t| t.reshape([-1])).collect::<Vec<_>>(), 0);
        let gv = values(&g);
        let (mut dz, mut dp_hand) = (vec![0f32; (b * h) as usize], vec![7f32; l.len()]);
        l.gradient(&p, xm, &z, &gv, &mut dz, &mut dp_hand);
        let mut dz_alone = vec![0f32; (b * h) as usize];
        l.hidden_gradient(&p, &z, b as usize, &gv, &mut dz_alone);
        assert_eq!(dz_alone, dz);
        let scale = dp_ref.abs().max().double_value(&[]);
        let mut dp_torch = vec![0f32; l.len()];
        l.to_torch(&dp_hand, &mut dp_torch);
        assert!(gap(&dp_torch, &dp_ref) <= 1e-5 * scale, "parameters");
        let dx = l.input_gradient(&p, &dz, b as usize, k, 2);
        assert!(
            gap(&dx, &dx_ref.narrow(1, k as i64, 2).contiguous()) < 1e-5,
            "input columns"
        );
        // One row of dy stands for every row.
        let one: Vec<f32> = [0.5f32, -1.0][..m as usize].to_vec();
        let mut dz_one = vec![0f32; (b * h) as usize];
        l.hidden_gradient(&p, &z, b as usize, &one, &mut dz_one);
        let every: Vec<f32> = (0..b).flat_map(|_| one.iter().copied()).collect();
        l.hidden_gradient(&p, &z, b as usize, &every, &mut dz);
        assert_eq!(dz_one, dz);
    }
}
