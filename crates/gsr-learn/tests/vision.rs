//! The vision models against PyTorch: outputs of torchvision-layout ResNets
//! and DINOv2-layout ViTs with random weights, and torchvision's frame
//! preparation, computed once by `tests/fixtures/make_vision_fixtures.py`,
//! `make_vit_fixtures.py` and `make_hf_vit_fixtures.py` (Hugging Face
//! transformers' own DINOv2 models) and committed.

use std::fs::File;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use gsr_learn::vision::preprocess::{Preprocess, ResizeFilter};
use gsr_learn::vision::resnet::{CpuResNet, load_resnet};
use gsr_learn::vision::vit::{CpuVit, VitLayout, load_vit};
use ndarray::{Array2, Array3, Array4, ArrayD};
use ndarray_npy::NpzReader;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn reference<D: ndarray::Dimension>(key: &str) -> ndarray::Array<f32, D> {
    let mut npz = NpzReader::new(File::open(fixture("vision_io.npz")).unwrap()).unwrap();
    let a: ArrayD<f32> = npz.by_name(key).unwrap();
    a.into_dimensionality().unwrap()
}

fn max_diff(a: impl IntoIterator<Item = f32>, b: impl IntoIterator<Item = f32>) -> f32 {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The embeddings of the fixture's frames by the ResNet in `file`, through
/// burn and through the folded CPU path, and the prefix found.
fn run(file: &str, depth: usize) -> (Array2<f32>, Array2<f32>, String) {
    let device = Device::flex();
    let loaded = load_resnet(&fixture(file), Some(depth), &device).unwrap();
    let x: Array4<f32> = reference("x");
    let (burn, folded) = both_paths(&loaded.net, &x);
    assert_eq!(burn.dim().1, loaded.layout.embedding_dim());
    (burn, folded, loaded.prefix)
}

/// `net`'s embeddings of `x` through burn and through [`CpuResNet`].
fn both_paths(
    net: &gsr_learn::vision::resnet::ResNet,
    x: &Array4<f32>,
) -> (Array2<f32>, Array2<f32>) {
    let device = Device::flex();
    let shape = x.shape().to_vec();
    let input = Tensor::<4>::from_data(
        TensorData::new(
            x.iter().copied().collect::<Vec<_>>(),
            [shape[0], shape[1], shape[2], shape[3]],
        ),
        &device,
    );
    let y = net.forward(input);
    let [b, d] = y.dims();
    let values = y.into_data().try_to_vec::<f32>().unwrap();
    let burn = Array2::from_shape_vec((b, d), values).unwrap();
    let folded = CpuResNet::fold(net).unwrap().forward(x.view());
    (burn, folded)
}

/// A copy of the `.safetensors` fixture `file` in `dir` whose tensor `name`
/// is renamed (an `x` appended), so the file lacks it.
fn renamed(file: &str, name: &str, dir: &Path) -> PathBuf {
    let bytes = std::fs::read(fixture(file)).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    let map = header.as_object_mut().unwrap();
    let entry = map.remove(name).unwrap();
    map.insert(format!("{name}x"), entry);
    let text = serde_json::to_vec(&header).unwrap();
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + header_len..]);
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, out).unwrap();
    cut
}

#[test]
fn resnet18_from_safetensors_matches_torchvision() {
    let (ours, folded, prefix) = run("resnet18_w4.safetensors", 18);
    let theirs: Array2<f32> = reference("resnet18");
    let diff = max_diff(folded.iter().copied(), theirs.iter().copied());
    assert!(diff < 1e-4, "folded for the CPU: max abs difference {diff}");
    assert_eq!(prefix, "");
    let diff = max_diff(ours.iter().copied(), theirs.iter().copied());
    assert!(diff < 1e-4, "max abs difference {diff}");
}

#[test]
fn resnet50_from_an_r3m_pt_file_matches_torchvision() {
    let (ours, folded, prefix) = run("r3m50_w2.pt", 50);
    let theirs: Array2<f32> = reference("resnet50");
    let diff = max_diff(folded.iter().copied(), theirs.iter().copied());
    assert!(diff < 1e-4, "folded for the CPU: max abs difference {diff}");
    assert_eq!(prefix, "module.convnet.");
    let diff = max_diff(ours.iter().copied(), theirs.iter().copied());
    assert!(diff < 1e-4, "max abs difference {diff}");
}

/// The folded path against burn's on frame sizes whose convolutions and
/// pools meet the padding unevenly (odd sizes, a 33-pixel side that halves
/// to 17, 9, 5, 3), with the fixtures' non-trivial batch-norm statistics.
#[test]
fn folded_resnets_match_burn_at_odd_frame_sizes() {
    use rand::{Rng, SeedableRng};
    let device = Device::flex();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for (file, depth) in [("resnet18_w4.safetensors", 18), ("r3m50_w2.pt", 50)] {
        let loaded = load_resnet(&fixture(file), Some(depth), &device).unwrap();
        for (h, w) in [(33, 47), (32, 32), (41, 20)] {
            let x = Array4::from_shape_simple_fn((2, 3, h, w), || rng.random_range(-2.0f32..2.0));
            let (burn, folded) = both_paths(&loaded.net, &x);
            let diff = max_diff(burn.iter().copied(), folded.iter().copied());
            let scale = burn.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(scale > 0.1, "{file} {h}x{w}: embeddings all near zero");
            assert!(
                diff < 1e-4 * scale.max(1.0),
                "{file} {h}x{w}: max abs difference {diff}"
            );
        }
    }
}

#[test]
fn wrong_depths_and_missing_tensors_are_named() {
    let device = Device::flex();
    let err = load_resnet(&fixture("resnet18_w4.safetensors"), Some(50), &device).unwrap_err();
    assert!(err.contains("ResNet-18, not a ResNet-50"), "{err}");
    // Rename one tensor in a copy of the file: the error names the missing one.
    let dir = tempfile::tempdir().unwrap();
    let cut = renamed(
        "resnet18_w4.safetensors",
        "layer3.1.bn2.running_var",
        dir.path(),
    );
    let err = load_resnet(&cut, None, &device).unwrap_err();
    assert!(err.contains("layer3.1.bn2.running_var"), "{err}");
    let err = load_resnet(&fixture("vision_io.npz"), None, &device).unwrap_err();
    assert!(err.contains(".safetensors, .pt or .pth"), "{err}");
}

#[test]
fn frames_are_prepared_as_torchvision_prepares_them() {
    let mut npz = NpzReader::new(File::open(fixture("vision_io.npz")).unwrap()).unwrap();
    let frame: Array3<u8> = npz.by_name("frame").unwrap();
    let frames = frame.insert_axis(ndarray::Axis(0));
    let ours = Preprocess::imagenet().apply(frames.view()).unwrap();
    let theirs: Array3<f32> = reference("imagenet_every7");
    let strided = ours.slice(ndarray::s![0, .., ..;7, ..;7]);
    let diff = max_diff(strided.iter().copied(), theirs.iter().copied());
    assert!(
        diff < 1e-4,
        "Resize(256) + CenterCrop(224) + Normalize: {diff}"
    );
    let down = Preprocess {
        resize: Some(24),
        filter: ResizeFilter::Bilinear,
        crop: None,
        mean: vec![0.0],
        std: vec![1.0],
    }
    .apply(frames.view())
    .unwrap();
    let theirs: Array3<f32> = reference("down24");
    let diff = max_diff(down.iter().copied(), theirs.iter().copied());
    assert!(diff < 1e-4, "antialiased Resize(24): {diff}");
}

fn array_of<D: ndarray::Dimension>(npz: &str, key: &str) -> ndarray::Array<f32, D> {
    let mut npz = NpzReader::new(File::open(fixture(npz)).unwrap()).unwrap();
    let a: ArrayD<f32> = npz.by_name(key).unwrap();
    a.into_dimensionality().unwrap()
}

fn vit_reference<D: ndarray::Dimension>(key: &str) -> ndarray::Array<f32, D> {
    array_of("vit_io.npz", key)
}

/// The class tokens of `file`'s ViT for the inputs of 42, 56 and 84 px in
/// `io` (patch grids 3, 4, 6 against the learnt 4: position embeddings
/// resampled down, kept as learnt, resampled up) against PyTorch's.
fn vit_matches(io: &str, file: &str, outputs: &str, registers: usize, prefix: &str) {
    let device = Device::flex();
    let loaded = load_vit(&fixture(file), Some(4), &device).unwrap();
    assert_eq!(loaded.prefix, prefix);
    assert_eq!(loaded.hugging_face, io == "vit_hf_io.npz");
    assert_eq!(
        loaded.layout,
        VitLayout {
            width: 32,
            depth: 2,
            heads: 4,
            patch: 14,
            grid: 4,
            registers
        }
    );
    let frozen = CpuVit::read(&loaded.net).unwrap();
    for side in [42, 56, 84] {
        let x: Array4<f32> = array_of(io, &format!("x{side}"));
        let input = Tensor::<4>::from_data(
            TensorData::new(x.iter().copied().collect::<Vec<_>>(), [2, 3, side, side]),
            &device,
        );
        let ours = loaded
            .net
            .forward(input)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let theirs: Array2<f32> = array_of(io, &format!("{outputs}{side}"));
        let diff = max_diff(ours, theirs.iter().copied());
        assert!(
            diff < 1e-4,
            "{file} at {side} px: max abs difference {diff}"
        );
        let folded = frozen.forward(x.view()).unwrap();
        let diff = max_diff(folded.iter().copied(), theirs.iter().copied());
        assert!(
            diff < 1e-4,
            "{file} at {side} px on the CPU path: max abs difference {diff}"
        );
    }
    // Frames cut down to whole patches, as burn's convolution cuts them.
    let x = Array4::from_shape_fn((3, 3, 45, 31), |(b, c, y, x)| {
        ((b * 7 + c * 3 + y * 5 + x) % 11) as f32 / 5.0 - 1.0
    });
    let burn = loaded
        .net
        .forward(Tensor::<4>::from_data(
            TensorData::new(x.iter().copied().collect::<Vec<_>>(), [3, 3, 45, 31]),
            &device,
        ))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let folded = frozen.forward(x.view()).unwrap();
    let diff = max_diff(folded.iter().copied(), burn);
    assert!(
        diff < 1e-4,
        "{file} at 45 x 31 px: max abs difference {diff}"
    );
    assert!(
        frozen
            .forward(Array4::zeros((1, 3, 13, 28)).view())
            .is_err()
    );
}

#[test]
fn dinov2_with_registers_from_safetensors_matches_pytorch() {
    vit_matches("vit_io.npz", "dinov2_w32_reg.safetensors", "reg", 2, "");
}

#[test]
fn dinov2_from_a_training_checkpoint_pth_matches_pytorch() {
    vit_matches("vit_io.npz", "dinov2_w32.pth", "plain", 0, "backbone.");
}

/// Hugging Face `transformers` files: query / key / value joined, the
/// position grid resampled as transformers does, against its own models.
#[test]
fn dinov2_in_hugging_face_layout_matches_transformers() {
    // transformers 5 names, with registers.
    vit_matches(
        "vit_hf_io.npz",
        "dinov2_hf_w32_reg.safetensors",
        "reg",
        2,
        "",
    );
    // The hub's names, inside an image classifier (`dinov2.` prefix).
    vit_matches("vit_hf_io.npz", "dinov2_hf_w32.bin", "plain", 0, "dinov2.");
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    for (tensor, named) in [
        (
            "encoder.layer.1.attention.k_proj.bias",
            "has no tensor encoder.layer.1.attention.attention.key.bias (or encoder.layer.1.attention.k_proj.bias",
        ),
        (
            "encoder.layer.0.layer_scale2.lambda1",
            "has no tensor encoder.layer.0.layer_scale2.lambda1",
        ),
        ("layernorm.weight", "has no tensor layernorm.weight"),
    ] {
        let cut = renamed("dinov2_hf_w32_reg.safetensors", tensor, dir.path());
        let err = load_vit(&cut, Some(4), &device).unwrap_err();
        assert!(err.contains(named), "{tensor}: {err}");
    }
}

#[test]
fn dinov2_files_with_missing_tensors_or_odd_widths_are_named() {
    let device = Device::flex();
    // Width 32 is not a multiple of DINOv2's 64-wide heads unless told.
    let err = load_vit(&fixture("dinov2_w32_reg.safetensors"), None, &device).unwrap_err();
    assert!(
        err.contains("not a multiple of DINOv2's 64-wide heads"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let cut = renamed(
        "dinov2_w32_reg.safetensors",
        "blocks.1.ls2.gamma",
        dir.path(),
    );
    let err = load_vit(&cut, Some(4), &device).unwrap_err();
    assert!(err.contains("has no tensor blocks.1.ls2.gamma"), "{err}");
    let err = load_vit(&fixture("resnet18_w4.safetensors"), None, &device).unwrap_err();
    assert!(err.contains("not a DINOv2 ViT"), "{err}");
}

#[test]
fn frames_are_prepared_as_dinov2_prepares_them() {
    let mut npz = NpzReader::new(File::open(fixture("vit_io.npz")).unwrap()).unwrap();
    let frame: Array3<u8> = npz.by_name("frame").unwrap();
    let frames = frame.insert_axis(ndarray::Axis(0));
    let ours = Preprocess::dinov2().apply(frames.view()).unwrap();
    let theirs: Array3<f32> = vit_reference("dinov2_every7");
    let strided = ours.slice(ndarray::s![0, .., ..;7, ..;7]);
    let diff = max_diff(strided.iter().copied(), theirs.iter().copied());
    assert!(
        diff < 1e-4,
        "Resize(256, BICUBIC) + CenterCrop(224) + Normalize: {diff}"
    );
}
