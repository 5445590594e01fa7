use std::path::Path;

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::weights::{KeyRules, LoadReport, load_official};
use obvln_vlnbert::{VlnBertError, init};

/// `VisionTransformer(img_size, patch_size, embed_dim, depth, num_heads, mlp_ratio, qkv_bias,
/// num_classes)`; LayerNorm eps 1e-6 and exact GELU as timm's defaults.
#[derive(Config, Debug, PartialEq)]
pub struct VitConfig {
    #[config(default = 224)]
    pub img_size: usize,
    #[config(default = 16)]
    pub patch_size: usize,
    #[config(default = 768)]
    pub embed_dim: usize,
    #[config(default = 12)]
    pub depth: usize,
    #[config(default = 12)]
    pub num_heads: usize,
    #[config(default = 4.0)]
    pub mlp_ratio: f64,
    #[config(default = true)]
    pub qkv_bias: bool,
    /// 1000 for the ImageNet head (its logits are the released file's columns 768..1768).
    #[config(default = 1000)]
    pub num_classes: usize,
    #[config(default = 1e-6)]
    pub layer_norm_eps: f64,
}

impl VitConfig {
    /// `vit_base_patch16_224`.
    pub fn base() -> Self {
        Self::new()
    }

    pub fn num_patches(&self) -> usize {
        (self.img_size / self.patch_size).pow(2)
    }

    pub fn init(&self, device: &Device) -> VisionTransformer {
        let d = self.embed_dim;
        let hidden = (d as f64 * self.mlp_ratio) as usize;
        let ln = |device: &Device| init::layer_norm(d, self.layer_norm_eps, device);
        VisionTransformer {
            patch_embed: PatchEmbed {
                proj: Conv2dConfig::new([3, d], [self.patch_size, self.patch_size])
                    .with_stride([self.patch_size, self.patch_size])
                    .init(device),
            },
            cls_token: Param::from_tensor(Tensor::zeros([1, 1, d], device)),
            pos_embed: Param::from_tensor(Tensor::zeros([1, 1 + self.num_patches(), d], device)),
            blocks: (0..self.depth)
                .map(|_| Block {
                    norm1: ln(device),
                    attn: Attention {
                        qkv: burn::nn::LinearConfig::new(d, 3 * d)
                            .with_bias(self.qkv_bias)
                            .init(device),
                        proj: init::torch_linear(d, d, device),
                        num_heads: self.num_heads,
                    },
                    norm2: ln(device),
                    mlp: Mlp {
                        fc1: init::torch_linear(d, hidden, device),
                        fc2: init::torch_linear(hidden, d, device),
                    },
                })
                .collect(),
            norm: ln(device),
            head: init::torch_linear(d, self.num_classes, device),
            patch_size: self.patch_size,
        }
    }
}

/// `PatchEmbed`: a stride-P convolution, flattened to tokens.
#[derive(Module, Debug)]
pub struct PatchEmbed {
    pub proj: Conv2d,
}

impl PatchEmbed {
    /// `[B, 3, H, W]` → `[B, (H/P)·(W/P), D]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<3> {
        let x = self.proj.forward(images);
        let [b, d, h, w] = x.dims();
        x.reshape([b, d, h * w]).swap_dims(1, 2)
    }
}

/// `Attention`: fused qkv, scaled dot product, output projection.
#[derive(Module, Debug)]
pub struct Attention {
    pub qkv: Linear,
    pub proj: Linear,
    pub num_heads: usize,
}

impl Attention {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, n, d] = x.dims();
        let (h, dh) = (self.num_heads, d / self.num_heads);
        // [B, N, 3, H, Dh] → [3, B, H, N, Dh]
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, n, 3, h, dh])
            .permute([2, 0, 3, 1, 4]);
        let part = |i: usize| qkv.clone().narrow(0, i, 1).reshape([b, h, n, dh]);
        let (q, k, v) = (part(0), part(1), part(2));
        let scale = (dh as f64).powf(-0.5);
        let attn = softmax(q.matmul(k.swap_dims(2, 3)) * scale, 3);
        let out = attn.matmul(v).swap_dims(1, 2).reshape([b, n, d]);
        self.proj.forward(out)
    }
}

/// `Mlp`: fc1, exact GELU, fc2.
#[derive(Module, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Mlp {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.fc2
            .forward(burn::tensor::activation::gelu(self.fc1.forward(x)))
    }
}

/// `Block`: pre-norm attention and MLP, each with a residual.
#[derive(Module, Debug)]
pub struct Block {
    pub norm1: LayerNorm,
    pub attn: Attention,
    pub norm2: LayerNorm,
    pub mlp: Mlp,
}

impl Block {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.attn.forward(self.norm1.forward(x));
        x.clone() + self.mlp.forward(self.norm2.forward(x))
    }
}

/// `VisionTransformer` with timm's module names.
#[derive(Module, Debug)]
pub struct VisionTransformer {
    pub patch_embed: PatchEmbed,
    pub cls_token: Param<Tensor<3>>,
    pub pos_embed: Param<Tensor<3>>,
    pub blocks: Vec<Block>,
    pub norm: LayerNorm,
    pub head: Linear,
    pub patch_size: usize,
}

impl VisionTransformer {
    /// All tokens after the final LayerNorm, `[B, 1 + N, D]` (modern timm's `forward_features`).
    pub fn tokens(&self, images: Tensor<4>) -> Tensor<3> {
        let x = self.patch_embed.forward(images);
        let [b, _, d] = x.dims();
        let cls = self.cls_token.val().expand([b, 1, d]);
        let mut x = Tensor::cat(vec![cls, x], 1) + self.pos_embed.val();
        for block in &self.blocks {
            x = block.forward(x);
        }
        self.norm.forward(x)
    }

    /// timm 0.4.8's `forward_features`: token 0 after the final LayerNorm, `[B, D]` (the feature
    /// of `pth_vit_base_patch16_224_imagenet.hdf5` and `inpaint_features.hdf5`).
    pub fn forward_features(&self, images: Tensor<4>) -> Tensor<2> {
        let t = self.tokens(images);
        let [b, _, d] = t.dims();
        t.narrow(1, 0, 1).reshape([b, d])
    }

    /// The ImageNet logits `[B, classes]` of [`Self::forward_features`].
    pub fn logits(&self, features: Tensor<2>) -> Tensor<2> {
        self.head.forward(features)
    }

    /// Loads a timm state dict (safetensors or `.pth`), keys as timm names them; other keys in
    /// the file are reported unused.
    pub fn load_timm(&mut self, path: &Path) -> Result<LoadReport, VlnBertError> {
        let rules = KeyRules::bert().with_prefix(r"(module\.)?");
        let report = load_official(self, path, &rules)?;
        Ok(report)
    }
}
