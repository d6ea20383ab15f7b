//! DDPG (Sec. IV-A, Eq. 12–14, Fig. 7): a deterministic actor μ(S) with tanh output, a critic
//! Q(S, A), their target copies updated softly (Eq. 12), and Adam on both (Table 2).
//!
//! The four networks live in Rust memory and are computed by [`crate::dense`], forward and
//! backward (docs/agent.md Sec. 3, "DDPG in Rust memory"); their var stores are a mirror,
//! brought up to date when read, for checkpoints.

use anyhow::{bail, Context, Result};
use std::cell::Cell;
use std::collections::HashMap;
use std::path::Path;
use tch::nn;
use tch::{Device, Tensor};

use crate::config::{AgentConfig, ACTION_DIM};
use crate::dense::{Base, Layout, Mat};
use crate::mlp::Mlp2;
use crate::optim::{named_parameters, Adam, Optimizer};
use crate::replay::{rows_of, Transitions};

/// Losses of one DDPG update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdpgLosses {
    /// Eq. 14: mean squared TD error.
    pub critic: f64,
    /// −mean Q(S, μ(S)) (the objective whose gradient is Eq. 13).
    pub actor: f64,
}

/// One of DDPG's four networks (its discriminant is its place in `Ddpg::nets`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Net {
    /// μ(S): state → hidden → 2, tanh.
    Actor = 0,
    /// Q(S, A): [state, action] → hidden → 1.
    Critic = 1,
    /// μ' (Eq. 12).
    ActorTarget = 2,
    /// Q' (Eq. 12).
    CriticTarget = 3,
}

/// A network's parameters in Rust memory (in its [`Layout`]'s order, `layout` below), and its
/// var store with the flat buffer that holds the var store's variables (in the optimizer's
/// order, torch's layout).
#[derive(Debug)]
struct Stored {
    params: Vec<f32>,
    vs: nn::VarStore,
    flat: Tensor,
}

impl Stored {
    /// Writes the parameters into the var store.
    fn mirror(&self, layout: &Layout) {
        let t = Tensor::from_slice(&self.torch_order(layout));
        tch::no_grad(|| self.flat.shallow_clone().copy_(&t));
    }

    /// Reads the parameters back from the var store.
    fn pull(&mut self, layout: &Layout) {
        let n = self.params.len();
        let mut torch = vec![0.0; n];
        self.flat.copy_data(&mut torch, n);
        layout.from_torch(&torch, &mut self.params);
    }

    /// The parameters in the var store's order.
    fn torch_order(&self, layout: &Layout) -> Vec<f32> {
        let mut torch = vec![0.0; self.params.len()];
        layout.to_torch(&self.params, &mut torch);
        torch
    }
}

/// The layout of each of the four networks, in [`Net`]'s order: each target is laid out as
/// its source.
fn layouts<'a>(actor: &'a Layout, critic: &'a Layout) -> [&'a Layout; 4] {
    [actor, critic, actor, critic]
}

/// The per-update working memory, kept between updates to spare the allocations.
#[derive(Debug, Default)]
struct Scratch {
    /// The critic's first layer from the batch's states (both steps share it).
    lead: Vec<f32>,
    /// An actor's first layer (pre-activation, then hidden).
    za: Vec<f32>,
    /// A critic's first layer.
    zc: Vec<f32>,
    /// ∂L at the actor's output before tanh.
    pre: Vec<f32>,
    /// μ(S) or μ'(S').
    mu: Vec<f32>,
    /// A critic's output, then its ∂L.
    q: Vec<f32>,
    /// Q'(S', μ'(S')), then the TD target.
    target: Vec<f32>,
    /// ∂L/∂z of the actor and of the critic.
    dza: Vec<f32>,
    dzc: Vec<f32>,
}

/// A buffer of exactly `n` elements from `v`.
fn sized(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    v.resize(n, 0.0);
    &mut v[..n]
}

/// Actor, critic, their targets and optimizers.
#[derive(Debug)]
pub struct Ddpg {
    /// In [`Net`]'s order.
    nets: [Stored; 4],
    actor_layout: Layout,
    critic_layout: Layout,
    actor_opt: Adam,
    critic_opt: Adam,
    /// Where each step's backward pass writes its gradient, laid out like its network.
    actor_grad: Vec<f32>,
    critic_grad: Vec<f32>,
    scratch: Scratch,
    /// Whether the var stores hold the parameters as they are.
    mirrored: Cell<bool>,
    gamma: f64,
    soft_update: f64,
    reward_scale: f64,
    /// The config's learning rates (actor, critic), before any [`Ddpg::scale_learning_rates`].
    base_lr: (f64, f64),
}

impl Ddpg {
    /// Fresh networks for `cfg` (torch's generator draws their initialization, as
    /// `nn::linear` does); the targets start as copies. DDPG computes on the CPU only.
    pub fn new(cfg: &AgentConfig, device: Device) -> Result<Ddpg> {
        if device != Device::Cpu {
            bail!("DDPG's networks are computed on the CPU; device {device:?} is not supported");
        }
        let d = cfg.ddpg_state_dim();
        let build = |name: &str, input: i64, hidden: i64, output: i64| {
            let vs = nn::VarStore::new(device);
            let _ = Mlp2::new(&(vs.root() / name), input, hidden, output);
            vs
        };
        let actor_vs = build("actor", d, cfg.actor_hidden, ACTION_DIM);
        let critic_vs = build("critic", d + ACTION_DIM, cfg.critic_hidden, 1);
        let mut actor_target_vs = build("actor", d, cfg.actor_hidden, ACTION_DIM);
        let mut critic_target_vs = build("critic", d + ACTION_DIM, cfg.critic_hidden, 1);
        actor_target_vs
            .copy(&actor_vs)
            .context("copy the actor into its target")?;
        critic_target_vs
            .copy(&critic_vs)
            .context("copy the critic into its target")?;
        let adam = |vs: &nn::VarStore, lr: f64| {
            Adam::new(
                named_parameters(vs),
                lr,
                cfg.adam_beta1,
                cfg.adam_beta2,
                cfg.adam_eps,
            )
        };
        let (actor_opt, critic_opt) = (
            adam(&actor_vs, cfg.actor_lr),
            adam(&critic_vs, cfg.critic_lr),
        );
        let actor_layout = Layout::of("actor", actor_opt.parameters())?;
        let critic_layout = Layout::of("critic", critic_opt.parameters())?;
        let stored = |vs: nn::VarStore, flat: Tensor, layout: &Layout| {
            let mut s = Stored {
                params: vec![0.0; flat.numel()],
                vs,
                flat,
            };
            s.pull(layout);
            s
        };
        // Each target in one buffer too, in the same name order as its source's.
        let (actor_target_flat, critic_target_flat) = (
            buffer_like(&actor_target_vs, &actor_opt)?,
            buffer_like(&critic_target_vs, &critic_opt)?,
        );
        let nets = [
            stored(actor_vs, actor_opt.flat().shallow_clone(), &actor_layout),
            stored(critic_vs, critic_opt.flat().shallow_clone(), &critic_layout),
            stored(actor_target_vs, actor_target_flat, &actor_layout),
            stored(critic_target_vs, critic_target_flat, &critic_layout),
        ];
        Ok(Ddpg {
            actor_grad: vec![0.0; actor_layout.len()],
            critic_grad: vec![0.0; critic_layout.len()],
            nets,
            actor_layout,
            critic_layout,
            actor_opt,
            critic_opt,
            scratch: Scratch::default(),
            mirrored: Cell::new(true),
            gamma: cfg.gamma,
            soft_update: cfg.soft_update,
            reward_scale: cfg.reward_scale,
            base_lr: (cfg.actor_lr, cfg.critic_lr),
        })
    }

    /// Sets both optimizers' learning rates to the config's times `k` (docs/agent.md Sec. 3,
    /// the half-life).
    pub fn scale_learning_rates(&mut self, k: f64) {
        self.actor_opt.set_lr(self.base_lr.0 * k);
        self.critic_opt.set_lr(self.base_lr.1 * k);
    }

    fn stored(&self, net: Net) -> &Stored {
        &self.nets[net as usize]
    }

    /// `net`'s var store, holding its parameters as they are (for a checkpoint).
    pub fn var_store(&self, net: Net) -> &nn::VarStore {
        if !self.mirrored.get() {
            let layouts = layouts(&self.actor_layout, &self.critic_layout);
            for (s, layout) in self.nets.iter().zip(layouts) {
                s.mirror(layout);
            }
            self.mirrored.set(true);
        }
        &self.stored(net).vs
    }

    /// Loads `net`'s parameters from the safetensors file `path`, written from
    /// [`Ddpg::var_store`].
    pub fn load_var_store(&mut self, net: Net, path: &Path) -> Result<()> {
        // The file is now both the var store and the Rust copy; the others' mirror stays as
        // it was, current or due.
        let layout = layouts(&self.actor_layout, &self.critic_layout)[net as usize];
        let s = &mut self.nets[net as usize];
        s.vs.load(path)
            .with_context(|| format!("load {}", path.display()))?;
        s.pull(layout);
        Ok(())
    }

    /// μ(S) for a batch of states `[n, d]`.
    pub fn act(&self, state: &Tensor) -> Tensor {
        let (s, n) = rows_of(state, self.actor_layout.input);
        let (mut z, mut mu) = (Vec::new(), Vec::new());
        let d = self.actor_layout.input;
        let p = &self.stored(Net::Actor).params;
        actor_forward(
            &self.actor_layout,
            p,
            Mat::rows(&s, n, d, d),
            &mut z,
            &mut mu,
        );
        Tensor::from_slice(&mu).view([n as i64, ACTION_DIM])
    }

    /// Q(S, A) for states `[n, d]` and actions `[n, 2]`.
    pub fn q_value(&self, state: &Tensor, action: &Tensor) -> Tensor {
        let (l, d) = (&self.critic_layout, self.actor_layout.input);
        let (s, n) = rows_of(state, d);
        let (a, _) = rows_of(action, ACTION_DIM as usize);
        let (mut z, mut q) = (vec![0.0; n * l.hidden], vec![0.0; n]);
        let p = &self.stored(Net::Critic).params;
        l.pre_activation(p, Mat::rows(&s, n, d, d), 0, Base::Bias, &mut z);
        critic_forward(l, p, Base::Held, Mat::rows(&a, n, 2, 2), &mut z, &mut q);
        Tensor::from_slice(&q).view([n as i64, 1])
    }

    /// [`Ddpg::update_rows`] on a batch given as tensors (the imagined batches).
    pub fn update(&mut self, b: &Transitions) -> DdpgLosses {
        let width = 2 * self.actor_layout.input + ACTION_DIM as usize + 2;
        self.update_rows(&rows_of(&b.rows(), width).0)
    }

    /// One update of actor (Eq. 13), critic (Eq. 14) and targets (Eq. 12) on a batch of
    /// replay rows S | A | R | S' | terminated, one after another, as
    /// [`crate::replay::ReplayBuffer::sample_rows`] writes them. The actor step comes first
    /// and ascends the critic as it is before this update's critic step (docs/agent.md
    /// Sec. 3, "The actor step first"); the part of the critic's first layer from the
    /// batch's states is the same in both steps' passes and computed once.
    pub fn update_rows(&mut self, rows: &[f32]) -> DdpgLosses {
        let d = self.actor_layout.input;
        let width = 2 * d + ACTION_DIM as usize + 2;
        assert!(
            !rows.is_empty() && rows.len().is_multiple_of(width),
            "a batch of DDPG's row width {width}, not {} floats",
            rows.len()
        );
        let bs = rows.len() / width;
        let sc = &mut self.scratch;
        let batch = Batch {
            rows,
            b: bs,
            d,
            width,
        };
        let (cl, hc) = (&self.critic_layout, self.critic_layout.hidden);
        cl.pre_activation(
            &self.nets[1].params,
            batch.state(),
            0,
            Base::Bias,
            sized(&mut sc.lead, bs * hc),
        );
        let actor = self.actor_step(&batch);
        let critic = self.critic_step(&batch);
        let [a, c, at, ct] = &mut self.nets;
        soft_update(&mut at.params, &a.params, self.soft_update);
        soft_update(&mut ct.params, &c.params, self.soft_update);
        self.mirrored.set(false);
        DdpgLosses { critic, actor }
    }

    /// One Adam step of the actor up the gradient of mean Q(S, μ(S)) (the critic's weights
    /// get no gradient), back-propagated by hand (docs/agent.md Sec. 3) through the critic
    /// as it is before this update; the critic's first layer from the states is in
    /// `scratch.lead`. Returns the loss, −mean Q.
    fn actor_step(&mut self, batch: &Batch<'_>) -> f64 {
        let (al, cl, sc) = (&self.actor_layout, &self.critic_layout, &mut self.scratch);
        let [actor, critic, ..] = &mut self.nets;
        let (b, d, ha, hc) = (batch.b, batch.d, al.hidden, cl.hidden);
        actor_forward(al, &actor.params, batch.state(), &mut sc.za, &mut sc.mu);
        let zc = sized(&mut sc.zc, b * hc);
        let q = sized(&mut sc.q, b);
        let mu = Mat::rows(&sc.mu, b, 2, 2);
        critic_forward(cl, &critic.params, Base::Rows(&sc.lead), mu, zc, q);
        let loss = -q.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
        // ∂L/∂Q = −1/B, the same for every row (one row, broadcast), through the critic to
        // its action columns, then through tanh.
        let dq = [-1.0 / b as f32];
        cl.hidden_gradient(&critic.params, &sc.zc, b, &dq, sized(&mut sc.dzc, b * hc));
        let dmu = cl.input_gradient(&critic.params, &sc.dzc, b, d, 2);
        let dpre = sized(&mut sc.pre, b * 2);
        for ((g, &dm), &m) in dpre.iter_mut().zip(&dmu).zip(&sc.mu) {
            *g = dm * (1.0 - m * m);
        }
        let dza = sized(&mut sc.dza, b * ha);
        al.gradient(
            &actor.params,
            batch.state(),
            &sc.za,
            &sc.pre,
            dza,
            &mut self.actor_grad,
        );
        self.actor_opt
            .step_slice(&mut actor.params, &self.actor_grad);
        loss
    }

    /// One Adam step of the critic down the mean squared TD error, with the target
    /// y = scale·R + (1 − terminated)·γ·Q'(S', μ'(S')), back-propagated by hand. Returns the
    /// loss.
    fn critic_step(&mut self, batch: &Batch<'_>) -> f64 {
        let (al, cl, sc) = (&self.actor_layout, &self.critic_layout, &mut self.scratch);
        let [_, critic, actor_target, critic_target] = &mut self.nets;
        let (b, hc) = (batch.b, cl.hidden);
        let s2 = batch.next_state();
        actor_forward(al, &actor_target.params, s2, &mut sc.za, &mut sc.mu);
        let zc = sized(&mut sc.zc, b * hc);
        cl.pre_activation(&critic_target.params, s2, 0, Base::Bias, zc);
        // Q'(S', μ'(S')), then the TD target y in its place.
        let target = sized(&mut sc.target, b);
        let mu2 = Mat::rows(&sc.mu, b, 2, 2);
        critic_forward(cl, &critic_target.params, Base::Held, mu2, zc, target);
        let (scale, gamma) = (self.reward_scale as f32, self.gamma as f32);
        for (r, next_q) in target.iter_mut().enumerate() {
            let (reward, done) = batch.reward_and_done(r);
            *next_q = reward * scale + (1.0 - done) * *next_q * gamma;
        }
        let zc = sized(&mut sc.zc, b * hc);
        let q = sized(&mut sc.q, b);
        critic_forward(
            cl,
            &critic.params,
            Base::Rows(&sc.lead),
            batch.action(),
            zc,
            q,
        );
        // ∂L/∂Q = 2 (Q − y) / B, in Q's place.
        let mut loss = 0.0;
        for (q, &y) in q.iter_mut().zip(&sc.target) {
            let err = *q - y;
            loss += f64::from(err) * f64::from(err);
            *q = err * (2.0 / b as f32);
        }
        let dq = &sc.q[..b];
        cl.gradient(
            &critic.params,
            batch.state_action(),
            &sc.zc,
            dq,
            sized(&mut sc.dzc, b * hc),
            &mut self.critic_grad,
        );
        self.critic_opt
            .step_slice(&mut critic.params, &self.critic_grad);
        loss / b as f64
    }

    /// Both optimizers' state, named, for a checkpoint, in torch's layout (each moment
    /// shaped and ordered as its parameter is in the var store).
    pub fn optimizer_state(&self) -> Vec<(String, Tensor)> {
        let mut out: Vec<(String, Tensor)> = Vec::new();
        for (prefix, opt, layout) in [
            ("actor_opt", &self.actor_opt, &self.actor_layout),
            ("critic_opt", &self.critic_opt, &self.critic_layout),
        ] {
            out.extend(opt.state().into_iter().map(|(k, v)| {
                let v = if moment_of_w1(layout, &k) {
                    layout.w1_to_torch(&v)
                } else {
                    v
                };
                (format!("{prefix}.{k}"), v)
            }));
        }
        out
    }

    /// Restores [`Ddpg::optimizer_state`].
    pub fn load_optimizer_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for (prefix, opt, layout) in [
            ("actor_opt", &mut self.actor_opt, &self.actor_layout),
            ("critic_opt", &mut self.critic_opt, &self.critic_layout),
        ] {
            let p = format!("{prefix}.");
            let sub: HashMap<String, Tensor> = named
                .iter()
                .filter_map(|(k, v)| {
                    let k = k.strip_prefix(&p)?;
                    let v = if moment_of_w1(layout, k) {
                        layout.w1_from_torch(v)
                    } else {
                        v.shallow_clone()
                    };
                    Some((k.to_owned(), v))
                })
                .collect();
            opt.load_state(&sub)?;
        }
        Ok(())
    }
}

/// Whether an optimizer's state entry `key` ("<parameter>.m" or ".v") is a moment of the
/// net's W₁, which the buffer holds transposed.
fn moment_of_w1(layout: &Layout, key: &str) -> bool {
    key.strip_suffix(".m")
        .or_else(|| key.strip_suffix(".v"))
        .is_some_and(|name| layout.is_w1(name))
}

/// A replayed batch in Rust memory: `b` rows of S | A | R | S' | done, `width` = 2d + 4.
struct Batch<'a> {
    rows: &'a [f32],
    b: usize,
    d: usize,
    width: usize,
}

impl<'a> Batch<'a> {
    fn state(&self) -> Mat<'a> {
        Mat::rows(self.rows, self.b, self.d, self.width)
    }

    fn action(&self) -> Mat<'a> {
        Mat::rows(&self.rows[self.d..], self.b, 2, self.width)
    }

    /// [S, A], the critic's input.
    fn state_action(&self) -> Mat<'a> {
        Mat::rows(self.rows, self.b, self.d + 2, self.width)
    }

    fn next_state(&self) -> Mat<'a> {
        Mat::rows(&self.rows[self.d + 3..], self.b, self.d, self.width)
    }

    fn reward_and_done(&self, r: usize) -> (f32, f32) {
        let row = &self.rows[r * self.width..(r + 1) * self.width];
        (row[self.d + 2], row[2 * self.d + 3])
    }
}

/// μ(x) = tanh(2FC(x)) into `y`, for the actor of layout `l` and parameters `p`; `z` keeps
/// the hidden layer.
fn actor_forward(l: &Layout, p: &[f32], x: Mat<'_>, z: &mut Vec<f32>, y: &mut Vec<f32>) {
    let n = x.nrows();
    let z = sized(z, n * l.hidden);
    l.pre_activation(p, x, 0, Base::Bias, z);
    let y = sized(y, n * l.output);
    l.finish(p, z, n, y);
    for v in y.iter_mut() {
        *v = v.tanh();
    }
}

/// Q into `q` for the critic of layout `l` and parameters `p`, from its first layer's share of
/// the states, `base`, and the actions' columns: z ← base + A W₁[:, d..]ᵀ, then the ReLU (kept
/// in `z`) and the output layer.
fn critic_forward(
    l: &Layout,
    p: &[f32],
    base: Base<'_>,
    actions: Mat<'_>,
    z: &mut [f32],
    q: &mut [f32],
) {
    let rows = actions.nrows();
    l.pre_activation(p, actions, l.input - ACTION_DIM as usize, base, z);
    l.finish(p, z, rows, q);
}

/// Eq. 12: θ' ← σ θ + (1 − σ) θ', as θ' + σ (θ − θ').
pub fn soft_update(target: &mut [f32], source: &[f32], sigma: f64) {
    let s = sigma as f32;
    crate::simd::widest(
        #[inline(always)]
        || {
            for (t, &v) in target.iter_mut().zip(source) {
                *t += s * (v - *t);
            }
        },
    );
}

/// The parameters of `target` (the target of `source`'s network) moved into one buffer
/// laid out like `source`'s: the two hold the same names in the same order, so element k of
/// one is element k of the other.
fn buffer_like(target: &nn::VarStore, source: &Adam) -> Result<Tensor> {
    let params = named_parameters(target);
    let names = |p: &[(String, Tensor)]| {
        p.iter()
            .map(|(n, t)| (n.clone(), t.size()))
            .collect::<Vec<_>>()
    };
    if names(&params) != names(source.parameters()) {
        anyhow::bail!("a target network's variables differ from its source's");
    }
    Ok(crate::optim::flatten(&params))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::Module;
    use tch::Kind;

    const NETS: [Net; 4] = [Net::Actor, Net::Critic, Net::ActorTarget, Net::CriticTarget];

    /// The `tuned` preset's DDPG with the belief off, torch seeded with `seed`.
    fn tuned_without_belief(seed: i64) -> (AgentConfig, Ddpg) {
        tch::manual_seed(seed);
        let mut cfg = AgentConfig::tuned();
        cfg.belief = false;
        let ddpg = Ddpg::new(&cfg, Device::Cpu).unwrap();
        (cfg, ddpg)
    }

    fn cpu() -> (Kind, Device) {
        (Kind::Float, Device::Cpu)
    }

    #[test]
    fn soft_update_is_eq_12() {
        let mut target = [1.0f32, 2.0];
        let source = [3.0f32, 6.0];
        soft_update(&mut target, &source, 0.25);
        // 0.25·3 + 0.75·1 = 1.5; 0.25·6 + 0.75·2 = 3.
        assert_eq!(target, [1.5, 3.0]);
        soft_update(&mut target, &source, 1.0);
        assert_eq!(target, [3.0, 6.0]);
    }

    /// `b` random states (each its own successor), random actions, reward 1, none terminal,
    /// from torch's generator; the states beside the batch.
    fn random_batch(cfg: &AgentConfig, b: i64) -> (Tensor, Transitions) {
        let state = Tensor::rand([b, cfg.ddpg_state_dim()], cpu());
        let batch = Transitions {
            state: state.shallow_clone(),
            action: Tensor::rand([b, 2], cpu()) * 2.0 - 1.0,
            reward: Tensor::ones([b, 1], cpu()),
            next_state: state.shallow_clone(),
            terminated: Tensor::zeros([b, 1], cpu()),
        };
        (state, batch)
    }

    /// Scaled learning rates scale Adam's steps: none at 0, half as long at 0.5.
    #[test]
    fn scaled_learning_rates_scale_the_steps() {
        let moved = |k: f64| {
            let (cfg, mut ddpg) = tuned_without_belief(9);
            ddpg.scale_learning_rates(k);
            tch::manual_seed(10);
            let (_, batch) = random_batch(&cfg, 16);
            let before = [ddpg.nets[0].params.clone(), ddpg.nets[1].params.clone()];
            ddpg.update(&batch);
            let after = [&ddpg.nets[0].params, &ddpg.nets[1].params];
            before
                .iter()
                .zip(after)
                .flat_map(|(b, a)| b.iter().zip(a).map(|(b, a)| a - b).collect::<Vec<f32>>())
                .collect::<Vec<f32>>()
        };
        assert!(moved(0.0).iter().all(|&d| d == 0.0), "lr 0 moves nothing");
        let (full, half) = (moved(1.0), moved(0.5));
        let largest = full.iter().fold(0.0f32, |m, d| m.max(d.abs()));
        assert!(largest > 1e-5, "{largest}");
        for (f, h) in full.iter().zip(&half) {
            assert!((h - 0.5 * f).abs() <= 1e-3 * largest, "{h} against {f} / 2");
        }
    }

    /// A torch copy of `net` (a 2FC net under `prefix`), for autograd to differentiate.
    fn torch_net(d: &Ddpg, net: Net, prefix: &str, l: &Layout) -> (nn::VarStore, Mlp2) {
        let mut vs = nn::VarStore::new(Device::Cpu);
        let m = Mlp2::new(
            &(vs.root() / prefix),
            l.input as i64,
            l.hidden as i64,
            l.output as i64,
        );
        vs.copy(d.var_store(net)).unwrap();
        (vs, m)
    }

    /// The var stores hold the parameters whenever they are read: after an update (where the
    /// target has followed by Eq. 12), and across a save and a load, after which the loaded
    /// DDPG acts and updates alike.
    #[test]
    fn the_var_stores_mirror_the_networks_across_updates_and_checkpoints() {
        let (cfg, mut ddpg) = tuned_without_belief(4);
        let check = |d: &Ddpg| {
            for (i, &net) in NETS.iter().enumerate() {
                let parts: Vec<Tensor> = named_parameters(d.var_store(net))
                    .iter()
                    .map(|(_, p)| p.reshape([-1]))
                    .collect();
                let held = Vec::<f32>::try_from(Tensor::cat(&parts, 0)).unwrap();
                let layout = layouts(&d.actor_layout, &d.critic_layout)[i];
                assert_eq!(held, d.nets[i].torch_order(layout), "{net:?}");
            }
        };
        check(&ddpg);
        assert_eq!(
            ddpg.nets[2].params, ddpg.nets[0].params,
            "targets start as copies"
        );
        let (state, batch) = random_batch(&cfg, 32);
        let mu = ddpg.act(&state);
        let target_before = ddpg.nets[2].params.clone();
        ddpg.update(&batch);
        check(&ddpg);
        assert!(!ddpg.act(&state).equal(&mu), "the update moved the actor");
        for ((t, b), a) in ddpg.nets[2]
            .params
            .iter()
            .zip(&target_before)
            .zip(&ddpg.nets[0].params)
        {
            let expected = b + (a - b) * cfg.soft_update as f32;
            assert!(
                (t - expected).abs() < 1e-6,
                "Eq. 12: {t} against {expected}"
            );
        }

        let dir = std::env::temp_dir().join(format!("explorer-ddpg-flat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut back = Ddpg::new(&cfg, Device::Cpu).unwrap();
        for (i, &net) in NETS.iter().enumerate() {
            let path = dir.join(format!("{i}.safetensors"));
            ddpg.var_store(net).save(&path).unwrap();
            back.load_var_store(net, &path).unwrap();
        }
        std::fs::remove_dir_all(&dir).unwrap();
        check(&back);
        assert!(
            back.act(&state).equal(&ddpg.act(&state)),
            "the loaded actor acts the same"
        );
        for (a, b) in ddpg.nets.iter().zip(&back.nets) {
            assert_eq!(a.params, b.params);
        }
    }

    /// A checkpoint's optimizer state is in torch's layout, though the buffer holds W₁
    /// transposed: after one update Adam's first moment is (1 − β₁) g, and its W₁ entry is
    /// that of the gradient put in torch's order. Restored into a second DDPG, the next
    /// updates are the first's, bit for bit.
    #[test]
    fn the_optimizer_state_is_saved_in_torchs_layout_and_restores_the_same_updates() {
        let (cfg, mut ddpg) = tuned_without_belief(6);
        let (_, batch) = random_batch(&cfg, 16);
        ddpg.update(&batch);
        let l = &ddpg.critic_layout;
        let mut grad = vec![0f32; l.len()];
        l.to_torch(&ddpg.critic_grad, &mut grad);
        let state: HashMap<String, Tensor> = ddpg.optimizer_state().into_iter().collect();
        let m = &state["critic_opt.critic.fc1.weight.m"];
        assert_eq!(m.size(), [l.hidden as i64, l.input as i64]);
        let m = Vec::<f32>::try_from(m.reshape([-1])).unwrap();
        let params = ddpg.critic_opt.parameters();
        let (_, r) = params
            .iter()
            .zip(crate::optim::ranges_of(params))
            .find(|((name, _), _)| name == "critic.fc1.weight")
            .unwrap();
        let w1 = &grad[r];
        let scale = w1.iter().fold(0f32, |a, g| a.max(g.abs()));
        assert!(scale > 0.0, "a gradient to compare");
        for (got, g) in m.iter().zip(w1) {
            let want = (1.0 - cfg.adam_beta1 as f32) * g;
            assert!((got - want).abs() <= 1e-6 * scale, "{got} against {want}");
        }

        let mut back = twin(&cfg, &ddpg);
        back.load_optimizer_state(&state).unwrap();
        for _ in 0..3 {
            assert_eq!(ddpg.update(&batch), back.update(&batch));
        }
        for (a, b) in ddpg.nets.iter().zip(&back.nets) {
            assert_eq!(a.params, b.params);
        }
    }

    /// The training loop's path, replay rows gathered into a buffer and read in place, makes
    /// the same update as a batch of tensors of the transitions that its generator drew.
    #[test]
    fn an_update_from_replay_rows_is_the_update_from_the_drawn_transitions() {
        use rand::Rng;
        let (cfg, mut ddpg) = tuned_without_belief(4);
        let mut twin = twin(&cfg, &ddpg);
        let (replay, stored) = random_replay(&cfg, 40);
        let mut rows = Vec::new();
        replay.sample_rows(32, &mut rand_pcg::Pcg64Mcg::new(5), &mut rows);
        assert_eq!(rows.len(), 32 * replay.width());
        // The same generator's draws, uniform in 0..40, pick the tensors' rows.
        let mut rng = rand_pcg::Pcg64Mcg::new(5);
        let drawn: Vec<i64> = (0..32).map(|_| rng.random_range(0..40i64)).collect();
        let idx = Tensor::from_slice(&drawn);
        let pick = |t: &Tensor| t.index_select(0, &idx);
        let tensors = Transitions {
            state: pick(&stored.state),
            action: pick(&stored.action),
            reward: pick(&stored.reward),
            next_state: pick(&stored.next_state),
            terminated: pick(&stored.terminated),
        };
        let (by_rows, by_tensors) = (ddpg.update_rows(&rows), twin.update(&tensors));
        assert_eq!(
            (by_rows.critic, by_rows.actor),
            (by_tensors.critic, by_tensors.actor)
        );
        for (a, b) in ddpg.nets.iter().zip(&twin.nets) {
            assert_eq!(a.params, b.params);
        }
    }

    /// Updates at the CPU's widest vector width (crate::simd) make the baseline build's
    /// updates bit for bit: the same losses and parameters after several updates (on a CPU
    /// with neither AVX2 nor AVX-512 the two are the same code).
    #[test]
    fn updates_at_the_widest_vector_width_have_the_baselines_bits() {
        let (cfg, mut wide) = tuned_without_belief(6);
        let mut baseline = twin(&cfg, &wide);
        let (replay, _) = random_replay(&cfg, 200);
        let mut rng = rand_pcg::Pcg64Mcg::new(9);
        let mut rows = Vec::new();
        for _ in 0..5 {
            replay.sample_rows(cfg.batch_size, &mut rng, &mut rows);
            let at_width = wide.update_rows(&rows);
            let at_baseline = crate::simd::at_baseline(|| baseline.update_rows(&rows));
            assert_eq!(at_width, at_baseline);
        }
        for (a, b) in wide.nets.iter().zip(&baseline.nets) {
            assert_eq!(a.params, b.params);
        }
        let s = Tensor::randn([7, cfg.ddpg_state_dim()], cpu());
        let mu = wide.act(&s);
        assert!(mu.equal(&crate::simd::at_baseline(|| baseline.act(&s))));
    }

    /// A replay memory of `n` random transitions (uniform states and actions, normal
    /// rewards, about 3 in 10 terminal), and those transitions.
    fn random_replay(cfg: &AgentConfig, n: i64) -> (crate::replay::ReplayBuffer, Transitions) {
        let d = cfg.ddpg_state_dim();
        let mut replay = crate::replay::ReplayBuffer::new(n as usize + 24, d as usize, 2);
        let state = Tensor::rand([n, d], cpu());
        let mut stored = batch_from(&state, &random_actions(n), 0.0);
        stored.reward = Tensor::randn([n, 1], cpu());
        stored.terminated = Tensor::rand([n, 1], cpu()).ge(0.7).to_kind(Kind::Float);
        replay.push(&stored);
        (replay, stored)
    }

    /// A batch of transitions from `state` and `action` with the given reward.
    fn batch_from(state: &Tensor, action: &Tensor, reward: f64) -> Transitions {
        let b = state.size()[0];
        Transitions {
            state: state.shallow_clone(),
            action: action.shallow_clone(),
            reward: Tensor::ones([b, 1], cpu()) * reward,
            next_state: state.flip([0]),
            terminated: Tensor::zeros([b, 1], cpu()),
        }
    }

    /// A second DDPG equal to `d`: its networks copied, its optimizers as fresh as `d`'s (so
    /// that tests beside this one, drawing from torch's generator, cannot tell them apart).
    fn twin(cfg: &AgentConfig, d: &Ddpg) -> Ddpg {
        let mut t = Ddpg::new(cfg, Device::Cpu).unwrap();
        for (a, b) in t.nets.iter_mut().zip(&d.nets) {
            a.params.clone_from(&b.params);
        }
        t.mirrored.set(false);
        t
    }

    fn random_actions(b: i64) -> Tensor {
        Tensor::rand([b, 2], cpu()) * 2.0 - 1.0
    }

    /// The actor step reads the critic as it was before the update: two updates whose
    /// batches share their states but not their rewards move the critics apart and the
    /// actors alike.
    #[test]
    fn the_actor_step_ascends_the_critic_before_this_updates_critic_step() {
        let (cfg, mut one) = tuned_without_belief(8);
        let mut two = twin(&cfg, &one);
        let state = Tensor::rand([64, cfg.ddpg_state_dim()], cpu());
        let action = random_actions(64);
        let low = batch_from(&state, &action, -5.0);
        let high = batch_from(&state, &action, 5.0);
        one.update(&low);
        two.update(&high);
        let critic = |d: &Ddpg| d.q_value(&state, &low.action);
        assert!(!critic(&one).equal(&critic(&two)), "the critics differ");
        assert!(one.act(&state).equal(&two.act(&state)), "the actors do not");
        // The next update's actor step reads the updated critics, and the actors part.
        let next = batch_from(&state, &action, 0.0);
        one.update(&next);
        two.update(&next);
        assert!(!one.act(&state).equal(&two.act(&state)));
    }

    /// The actions, Q values, and the gradients of the critic's loss (Eq. 14) and the actor's
    /// (Eq. 13), by torch and autograd, the gradients flattened in each optimizer's order.
    fn by_torch(d: &Ddpg, b: &Transitions) -> (Tensor, Tensor, Tensor, Tensor) {
        let (al, cl) = (&d.actor_layout, &d.critic_layout);
        let (actor_vs, actor) = torch_net(d, Net::Actor, "actor", al);
        let (critic_vs, critic) = torch_net(d, Net::Critic, "critic", cl);
        let (_a, actor_target) = torch_net(d, Net::ActorTarget, "actor", al);
        let (_c, critic_target) = torch_net(d, Net::CriticTarget, "critic", cl);
        let mu = |net: &Mlp2, s: &Tensor| net.forward(s).tanh();
        let q = |net: &Mlp2, s: &Tensor, a: &Tensor| net.forward(&Tensor::cat(&[s, a], 1));
        let target: Tensor = tch::no_grad(|| {
            let next_q = q(
                &critic_target,
                &b.next_state,
                &mu(&actor_target, &b.next_state),
            );
            &b.reward * d.reward_scale + (1.0 - &b.terminated) * next_q * d.gamma
        });
        let grads = |loss: &Tensor, vs: &nn::VarStore| {
            let params: Vec<Tensor> = named_parameters(vs).into_iter().map(|(_, p)| p).collect();
            let refs: Vec<&Tensor> = params.iter().collect();
            let g = Tensor::run_backward(&[loss], &refs, false, false);
            let parts: Vec<Tensor> = g.iter().map(|g| g.reshape([-1])).collect();
            Tensor::cat(&parts, 0)
        };
        let critic_loss = (q(&critic, &b.state, &b.action) - target)
            .square()
            .mean(Kind::Float);
        let actor_loss = -q(&critic, &b.state, &mu(&actor, &b.state)).mean(Kind::Float);
        (
            tch::no_grad(|| mu(&actor, &b.state)),
            tch::no_grad(|| q(&critic, &b.state, &b.action)),
            grads(&critic_loss, &critic_vs),
            grads(&actor_loss, &actor_vs),
        )
    }

    /// μ, Q and the hand-written backward passes give torch's values and autograd's
    /// gradients, to rounding, with the ReLUs active and inactive, at every level of the
    /// batch's rewards.
    #[test]
    fn the_networks_and_hand_written_gradients_are_torchs() {
        let (cfg, mut ddpg) = tuned_without_belief(11);
        let gap = |a: &Tensor, b: &Tensor| (a - b).abs().max().double_value(&[]);
        for k in 0..3 {
            let state = Tensor::randn([64, cfg.ddpg_state_dim()], cpu());
            let mut b = batch_from(&state, &random_actions(64), k as f64 - 1.0);
            b.terminated = Tensor::rand([64, 1], cpu()).round();
            let (mu, q, critic, actor) = by_torch(&ddpg, &b);
            assert!(gap(&ddpg.act(&b.state), &mu) < 1e-5, "μ");
            assert!(gap(&ddpg.q_value(&b.state, &b.action), &q) < 1e-4, "Q");
            ddpg.update(&b);
            for (name, by_hand, layout, reference) in [
                ("critic", &ddpg.critic_grad, &ddpg.critic_layout, &critic),
                ("actor", &ddpg.actor_grad, &ddpg.actor_layout, &actor),
            ] {
                let scale = reference.abs().max().double_value(&[]);
                let mut torch_order = vec![0f32; by_hand.len()];
                layout.to_torch(by_hand, &mut torch_order);
                let err = gap(&Tensor::from_slice(&torch_order), reference);
                assert!(scale > 1e-6, "{name}: a gradient to compare");
                assert!(
                    err <= 1e-5 * scale,
                    "{name} update {k}: {err} against {scale}"
                );
            }
        }
    }

    #[test]
    fn an_update_moves_q_towards_the_td_target_and_targets_lag() {
        let (cfg, mut ddpg) = tuned_without_belief(3);
        let b = 64;
        let state = Tensor::rand([b, cfg.ddpg_state_dim()], cpu());
        let batch = Transitions {
            state: state.shallow_clone(),
            action: Tensor::rand([b, 2], cpu()) * 2.0 - 1.0,
            reward: Tensor::ones([b, 1], cpu()) * 10.0,
            next_state: state.shallow_clone(),
            terminated: Tensor::ones([b, 1], cpu()),
        };
        // Terminal transitions: the target is reward_scale·R = 1 exactly.
        let before = ddpg.update(&batch).critic;
        let mut last = before;
        for _ in 0..200 {
            last = ddpg.update(&batch).critic;
        }
        assert!(last < 0.1 * before, "critic loss {before} → {last}");
        let gap = ddpg.nets[0]
            .params
            .iter()
            .zip(&ddpg.nets[2].params)
            .map(|(a, t)| (a - t).abs())
            .fold(0.0f32, f32::max);
        assert!(gap > 0.0, "the target must lag behind the online actor");
    }

    #[test]
    fn a_device_other_than_the_cpu_is_refused() {
        let e = Ddpg::new(&AgentConfig::tuned(), Device::Cuda(0)).unwrap_err();
        assert!(e.to_string().contains("CPU"), "{e}");
    }
}
