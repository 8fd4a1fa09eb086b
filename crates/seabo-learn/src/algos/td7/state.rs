//! TD7's state and what both gradient paths share: its networks as chains of linear layers
//! (the encoder, the actor, the twin critics), the copies of them that an update reads (the
//! fixed encoders, the targets), the Adam moments, the value clip, and the names of its
//! statistics.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{LearnError, Result};
use crate::learner::Stats;
use crate::nets::adam::{adam_polyak_tensors, AdamRule, Params, Polyak, TensorJob};
use crate::nets::host::NamedArray;
use crate::nets::mlp::find;

/// One linear layer in the host layout: `w` is `input x output`, row-major (`y = x w + b`).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Linear {
    pub input: usize,
    pub output: usize,
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

impl Linear {
    fn zeros(input: usize, output: usize) -> Self {
        Self { input, output, w: vec![0.0; input * output], b: vec![0.0; output] }
    }
}

/// A network as its linear layers, in the order of its names; also its gradients and Adam
/// moments.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Layers(pub Vec<Linear>);

impl Layers {
    /// PyTorch's default `nn.Linear` initialisation of layers of `(input, output)` widths:
    /// weights and biases uniform in `±1/sqrt(input)`.
    pub fn init(rng: &mut ChaCha8Rng, dims: &[(usize, usize)]) -> Self {
        Self(
            dims.iter()
                .map(|&(i, o)| {
                    let mut l = Linear::zeros(i, o);
                    let bound = 1.0 / (i as f64).sqrt();
                    for x in l.w.iter_mut().chain(l.b.iter_mut()) {
                        *x = rng.random_range(-bound..bound) as f32;
                    }
                    l
                })
                .collect(),
        )
    }

    pub fn zeros_like(&self) -> Self {
        Self(self.0.iter().map(|l| Linear::zeros(l.input, l.output)).collect())
    }

    /// Appends `{name}.{layer name}.weight` (PyTorch's layout, `out x in`) and `.bias`.
    fn export(&self, name: &str, names: &[&str], out: &mut Vec<NamedArray>) {
        for (l, layer) in self.0.iter().zip(names) {
            let (i, o) = (l.input, l.output);
            let mut values = vec![0f32; i * o];
            for r in 0..o {
                for c in 0..i {
                    values[r * i + c] = l.w[c * o + r];
                }
            }
            out.push(NamedArray { name: format!("{name}.{layer}.weight"), shape: vec![o, i], values });
            out.push(NamedArray { name: format!("{name}.{layer}.bias"), shape: vec![o], values: l.b.clone() });
        }
    }

    /// A network of this one's widths read from `arrays` (as [`Layers::export`] writes it).
    fn import(&self, name: &str, names: &[&str], arrays: &[NamedArray]) -> Result<Self> {
        let mut m = self.zeros_like();
        for (l, layer) in m.0.iter_mut().zip(names) {
            let (i, o) = (l.input, l.output);
            let w = find(arrays, &format!("{name}.{layer}.weight"), &[o, i])?;
            for r in 0..o {
                for c in 0..i {
                    l.w[c * o + r] = w[r * i + c];
                }
            }
            l.b.copy_from_slice(find(arrays, &format!("{name}.{layer}.bias"), &[o])?);
        }
        Ok(m)
    }

    /// `self += x`, tensor by tensor.
    pub fn add(&mut self, x: &Layers) {
        for (a, b) in self.tensors_mut().into_iter().zip(x.tensors()) {
            a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
        }
    }
}

impl Params for Layers {
    fn tensors(&self) -> Vec<&[f32]> {
        self.0.iter().flat_map(|l| [l.w.as_slice(), l.b.as_slice()]).collect()
    }
    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.0.iter_mut().flat_map(|l| [l.w.as_mut_slice(), l.b.as_mut_slice()]).collect()
    }
}

/// The encoder's layers: the state encoder `z_s = AvgL1Norm(f(s))` (three layers, ELU
/// between), then the state-action encoder `z_sa = g([z_s, a])` (three more).
pub(crate) const ENCODER_LAYERS: [&str; 6] = ["zs.0", "zs.1", "zs.2", "zsa.0", "zsa.1", "zsa.2"];
/// The actor's and each critic's four layers.
pub(crate) const LAYERS: [&str; 4] = ["0", "1", "2", "3"];
/// Index of the state-action encoder's first layer in the encoder.
pub(crate) const ZSA: usize = 3;

/// The networks an update trains, or their gradients, or an Adam moment of them.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Trained {
    pub encoder: Layers,
    pub actor: Layers,
    pub q: [Layers; 2],
}

impl Trained {
    /// Fresh networks for `o`-wide states and `a`-wide actions, hidden width `h`, embeddings
    /// `z` wide (the authors' shapes, PyTorch's initialisation, in their order of creation:
    /// actor, critics, encoder).
    pub fn init(rng: &mut ChaCha8Rng, o: usize, a: usize, h: usize, z: usize) -> Self {
        let actor = Layers::init(rng, &[(o, h), (h + z, h), (h, h), (h, a)]);
        let critic = [(o + a, h), (h + 2 * z, h), (h, h), (h, 1)];
        let q = [Layers::init(rng, &critic), Layers::init(rng, &critic)];
        let encoder = Layers::init(rng, &[(o, h), (h, h), (h, z), (z + a, h), (h, h), (h, z)]);
        Self { encoder, actor, q }
    }

    pub fn zeros_like(&self) -> Self {
        let [q1, q2] = &self.q;
        Self {
            encoder: self.encoder.zeros_like(),
            actor: self.actor.zeros_like(),
            q: [q1.zeros_like(), q2.zeros_like()],
        }
    }

    /// Each network with its names: `encoder`, `actor`, `q1`, `q2`.
    fn named(&self) -> [(&Layers, &'static str, &'static [&'static str]); 4] {
        let [q1, q2] = &self.q;
        [
            (&self.encoder, "encoder", &ENCODER_LAYERS),
            (&self.actor, "actor", &LAYERS),
            (q1, "q1", &LAYERS),
            (q2, "q2", &LAYERS),
        ]
    }

    fn export(&self, prefix: &str, out: &mut Vec<NamedArray>) {
        for (net, name, layers) in self.named() {
            net.export(&format!("{prefix}{name}"), layers, out);
        }
    }

    fn import(&self, prefix: &str, arrays: &[NamedArray]) -> Result<Self> {
        let [e, a, q1, q2] =
            self.named().map(|(net, name, layers)| net.import(&format!("{prefix}{name}"), layers, arrays));
        Ok(Self { encoder: e?, actor: a?, q: [q1?, q2?] })
    }
}

/// The authors' value clipping: the critic's targets are clamped to `[min_target,
/// max_target]`, the range of the targets seen up to the last target update (`[0, 0]` before
/// it); `max` and `min` track the range seen since the start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ValueClip {
    pub max: f32,
    pub min: f32,
    pub max_target: f32,
    pub min_target: f32,
}

impl Default for ValueClip {
    /// The authors' start: `max = -1e8`, `min = 1e8`, the clip `[0, 0]`.
    fn default() -> Self {
        Self { max: -1e8, min: 1e8, max_target: 0.0, min_target: 0.0 }
    }
}

/// The name of the value clip's tensor, `[max, min, max_target, min_target]`.
const VALUE_CLIP: &str = "value_clip";

/// One network's Adam step `step` at `lr` (no target).
fn adam_job<'a>(
    p: &'a mut Layers,
    g: &'a Layers,
    m: &'a mut Layers,
    v: &'a mut Layers,
    lr: f64,
    step: u64,
) -> TensorJob<'a> {
    let tensors = p.tensors_mut().into_iter().zip(g.tensors()).zip(m.tensors_mut()).zip(v.tensors_mut());
    let tensors = tensors.map(|(((p, g), m), v)| (p, g, m, v, None)).collect();
    TensorJob { tensors, order: Polyak::After, lr, step }
}

/// What a checkpoint holds besides the step: the trained networks, the copies the updates
/// read, their Adam moments and the value clip.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct State {
    pub nets: Trained,
    /// The encoder the critic and actor read (`fixed_encoder`), a copy of the trained one
    /// from the last target update; and the one before it (`fixed_encoder_target`), which
    /// the critic's targets read.
    pub fixed_encoder: Layers,
    pub fixed_encoder_target: Layers,
    pub target_actor: Layers,
    pub target_q: [Layers; 2],
    adam_m: Trained,
    adam_v: Trained,
    pub clip: ValueClip,
}

impl State {
    /// The state of a fresh learner: `nets`, every copy equal to its network, zero moments.
    pub fn new(nets: Trained) -> Self {
        Self {
            fixed_encoder: nets.encoder.clone(),
            fixed_encoder_target: nets.encoder.clone(),
            target_actor: nets.actor.clone(),
            target_q: nets.q.clone(),
            adam_m: nets.zeros_like(),
            adam_v: nets.zeros_like(),
            clip: ValueClip::default(),
            nets,
        }
    }

    /// Adam steps on `g` of the encoder (at `lr.0`) and the critics (at `lr.1`), step `t`.
    pub fn step_critics(&mut self, g: &Trained, rule: AdamRule, lr: (f64, f64), t: u64) {
        let (p, m, v) = (&mut self.nets, &mut self.adam_m, &mut self.adam_v);
        let ([p1, p2], [m1, m2], [v1, v2], [g1, g2]) = (&mut p.q, &mut m.q, &mut v.q, &g.q);
        let jobs = vec![
            adam_job(&mut p.encoder, &g.encoder, &mut m.encoder, &mut v.encoder, lr.0, t),
            adam_job(p1, g1, m1, v1, lr.1, t),
            adam_job(p2, g2, m2, v2, lr.1, t),
        ];
        adam_polyak_tensors(jobs, rule);
    }

    /// The actor's Adam step `step` on `g` at `lr`.
    pub fn step_actor(&mut self, g: &Trained, rule: AdamRule, lr: f64, step: u64) {
        let (p, m, v) = (&mut self.nets.actor, &mut self.adam_m.actor, &mut self.adam_v.actor);
        adam_polyak_tensors(vec![adam_job(p, &g.actor, m, v, lr, step)], rule);
    }

    /// The authors' target update: the targets become copies of the networks, the fixed
    /// encoders move one along (the target's becomes the fixed one, the fixed one the trained
    /// one), and the value clip takes the range seen.
    pub fn update_targets(&mut self) {
        self.target_actor.clone_from(&self.nets.actor);
        self.target_q.clone_from(&self.nets.q);
        std::mem::swap(&mut self.fixed_encoder_target, &mut self.fixed_encoder);
        self.fixed_encoder.clone_from(&self.nets.encoder);
        self.clip.max_target = self.clip.max;
        self.clip.min_target = self.clip.min;
    }

    pub fn export(&self) -> Vec<NamedArray> {
        let mut out = Vec::new();
        self.nets.export("", &mut out);
        self.fixed_encoder.export("fixed_encoder", &ENCODER_LAYERS, &mut out);
        self.fixed_encoder_target.export("fixed_encoder_target", &ENCODER_LAYERS, &mut out);
        self.target_actor.export("target_actor", &LAYERS, &mut out);
        for (net, name) in self.target_q.iter().zip(["target_q1", "target_q2"]) {
            net.export(name, &LAYERS, &mut out);
        }
        self.adam_m.export("adam_m.", &mut out);
        self.adam_v.export("adam_v.", &mut out);
        let c = self.clip;
        out.push(NamedArray {
            name: VALUE_CLIP.into(),
            shape: vec![4],
            values: vec![c.max, c.min, c.max_target, c.min_target],
        });
        out
    }

    pub fn import(&self, arrays: &[NamedArray]) -> Result<Self> {
        let enc = |name| self.fixed_encoder.import(name, &ENCODER_LAYERS, arrays);
        let net = |like: &Layers, name| like.import(name, &LAYERS, arrays);
        let clip = find(arrays, VALUE_CLIP, &[4])?;
        if clip.iter().any(|v| !v.is_finite()) || clip[3] > clip[2] {
            return Err(LearnError::Format(format!(
                "`{VALUE_CLIP}` must be finite with min_target <= max_target, got {clip:?} \
                 ([max, min, max_target, min_target])"
            )));
        }
        Ok(Self {
            nets: self.nets.import("", arrays)?,
            fixed_encoder: enc("fixed_encoder")?,
            fixed_encoder_target: enc("fixed_encoder_target")?,
            target_actor: net(&self.target_actor, "target_actor")?,
            target_q: [net(&self.target_q[0], "target_q1")?, net(&self.target_q[1], "target_q2")?],
            adam_m: self.adam_m.import("adam_m.", arrays)?,
            adam_v: self.adam_v.import("adam_v.", arrays)?,
            clip: ValueClip { max: clip[0], min: clip[1], max_target: clip[2], min_target: clip[3] },
        })
    }
}

/// An update's statistics: the encoder's and the critics' of this update, the actor's of the
/// latest actor update, in the order [`named_stats`] takes them.
pub(crate) const STATS: [&str; 7] =
    ["encoder_loss", "critic_loss", "q_mean", "priority_mean", "actor_loss", "bc_loss", "lambda"];

/// The statistics `values`, named ([`STATS`]).
pub(crate) fn named_stats(values: [f64; 7]) -> Stats {
    STATS.into_iter().zip(values).collect()
}
