//! Loading torchvision ResNet-18 weights (fixtures with torchvision's names at tiny widths,
//! written by tools/make_resnet_fixture.py): the trunk reproduces PyTorch's output.

use burn::tensor::{Device, Tensor, TensorData};
use morefusion_model::resnet::ResNetConfig;

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

#[test]
fn torchvision_weights_reproduce_pytorch_output() {
    let device = Device::flex();
    let reference: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fixture("resnet18_tiny_output.json")).unwrap())
            .unwrap();
    let want: Vec<f32> = reference["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let x: Vec<f32> = (0..2 * 3 * 32 * 32)
        .map(|i| (i % 17) as f32 / 8.0 - 1.0)
        .collect();
    for file in ["resnet18_tiny.pth", "resnet18_tiny.safetensors"] {
        let net = ResNetConfig::new()
            .with_widths([8, 8, 16, 16])
            .init(&device)
            .load_torchvision(&fixture(file))
            .unwrap();
        let input = Tensor::<4>::from_data(TensorData::new(x.clone(), [2, 3, 32, 32]), &device);
        let out = net.forward(input, false);
        assert_eq!(out.dims(), [2, 16, 4, 4]);
        let got = out.into_data().try_to_vec::<f32>().unwrap();
        let err = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 1e-3, "{file}: max difference {err} from PyTorch");
    }
    // Wrong widths or a missing file: errors, not panics.
    let wide = ResNetConfig::new().init(&device);
    let e = wide
        .load_torchvision(&fixture("resnet18_tiny.pth"))
        .unwrap_err();
    assert!(
        matches!(
            e,
            morefusion_model::ModelError::WeightsMismatch { .. }
                | morefusion_model::ModelError::WeightsLoad { .. }
        ),
        "{e:?}"
    );
    let e = ResNetConfig::new()
        .init(&device)
        .load_torchvision(&fixture("none.pth"))
        .unwrap_err();
    assert!(
        matches!(e, morefusion_model::ModelError::WeightsNotFound { .. }),
        "{e:?}"
    );
    assert!(e.to_string().contains("not found"), "{e}");
}
