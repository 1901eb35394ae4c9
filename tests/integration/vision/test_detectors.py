"""The shipped detectors on real images: ONNX matches TensorFlow, people found, nothing on cats."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

from drone_agent.vision.detectors import Detector, create, models_dir
from drone_agent.vision.detectors.onnx_ssd import OnnxSsdDetector
from drone_agent.vision.detectors.opencv_ssd import OpenCvSsdDetector
from searchlight.errors import StartupError

FIXTURE = Path(__file__).resolve().parents[2] / "fixtures/vision/ssdlite_tf_reference.npz"


def bgr(name: str) -> np.ndarray:
    img = getattr(skimage.data, name)()
    if img.ndim == 2:
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    return np.asarray(cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2BGR))


@pytest.fixture(scope="module")
def ssd() -> Detector:
    return create("ssdlite", threshold=0.5)


@pytest.mark.parametrize("name", ["astronaut", "camera", "chelsea", "coffee"])
def test_onnx_matches_tensorflow_raw_outputs(ssd: OnnxSsdDetector, name: str) -> None:
    with np.load(FIXTURE) as ref:
        enc_ref, logit_ref = ref[f"{name}/box_encodings"], ref[f"{name}/class_logits"]
    x = ssd.preprocess(bgr(name))[None]
    enc, logits = ssd.infer(x)
    # The fixture was recorded from an identical 300x300 RGB input (same OpenCV resize).
    np.testing.assert_allclose(enc[0], enc_ref, atol=2e-3)
    np.testing.assert_allclose(logits[0], logit_ref, atol=2e-3)


@pytest.mark.parametrize("detector", ["ssdlite", "ssdlite-int8", "ssdlite-opencv"])
@pytest.mark.parametrize(
    ("image", "people"), [("astronaut", 1), ("camera", 1), ("chelsea", 0), ("coffee", 0)]
)
def test_stock_model_finds_the_person_and_nothing_else(detector: str, image: str, people: int) -> None:
    det = DETECTORS.get(detector) or DETECTORS.setdefault(detector, create(detector, threshold=0.5))
    frame = bgr(image)
    found = det.detect(frame)
    assert len(found) == people, found
    for d in found:
        assert d.label == "person" and d.detector == detector and 0.5 <= d.score <= 1
        # The person fills most of these portraits.
        assert d.height > 0.6 * frame.shape[0]
        assert 0 <= d.x1 < d.x2 <= frame.shape[1] and 0 <= d.y1 < d.y2 <= frame.shape[0]


DETECTORS: dict[str, Detector] = {}


def test_opencv_dnn_matches_onnxruntime_on_every_head(ssd: OnnxSsdDetector) -> None:
    ocv = create("ssdlite-opencv")
    assert isinstance(ocv, OpenCvSsdDetector)
    x = ssd.preprocess(bgr("astronaut"))[None]
    e0, l0 = ssd.infer(x)
    e1, l1 = ocv.infer(x)
    # The last six anchors are the 1x1 grid that OpenCV 4.x gets wrong.
    np.testing.assert_allclose(e1, e0, atol=1e-3)
    np.testing.assert_allclose(l1[:, -6:], l0[:, -6:], atol=1e-3)


def test_timing_per_stage(ssd: Detector) -> None:
    ssd.detect(bgr("astronaut"))
    stages = ssd.timer.summary()
    assert {"preprocess", "infer", "postprocess"} <= stages.keys()
    assert all(v >= 0 for v in stages.values())


def test_baselines_behind_the_same_interface() -> None:
    for name in ("hog", "haar"):
        det = create(name)
        out = det.detect(bgr("coffee"))
        assert isinstance(out, list)
        assert det.name == name and det.runtime.startswith("opencv")
    # HOG finds the standing astronaut (it needs about 100 px tall people).
    assert create("hog").detect(bgr("astronaut"))


def copy_models(tmp_path: Path) -> Path:
    for f in models_dir().glob("ssdlite_mobilenet_v2_person*"):
        shutil.copy(f, tmp_path / f.name)
    return tmp_path


def test_missing_model_names_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = copy_models(tmp_path)
    (d / "ssdlite_mobilenet_v2_person.onnx").unlink()
    monkeypatch.setenv("SEARCHLIGHT_MODELS_DIR", str(d))
    with pytest.raises(StartupError, match=r"not found: .*ssdlite_mobilenet_v2_person\.onnx"):
        create("ssdlite")


def test_corrupt_model_names_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = copy_models(tmp_path)
    p = d / "ssdlite_mobilenet_v2_person_int8.onnx"
    p.write_bytes(p.read_bytes()[:1000])
    monkeypatch.setenv("SEARCHLIGHT_MODELS_DIR", str(d))
    with pytest.raises(StartupError, match=r"corrupt.*ssdlite_mobilenet_v2_person_int8\.onnx") as e:
        create("ssdlite-int8")
    assert "\n" not in str(e.value)


def test_unloadable_model_given_by_path_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "broken.onnx"
    p.write_bytes(b"not a model")
    with pytest.raises(StartupError, match=r"cannot be loaded: .*broken\.onnx"):
        create("ssdlite", model_path=str(p))


def test_unknown_detector_and_setting() -> None:
    with pytest.raises(StartupError, match="unknown detector"):
        create("yolo")
    with pytest.raises(StartupError, match="bad settings"):
        create("hog", colour=True)
    with pytest.raises(StartupError, match="threshold"):
        create("ssdlite", threshold=2.0)


def test_paper_model_without_files_says_how_to_get_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SEARCHLIGHT_MODELS_DIR", str(tmp_path))
    with pytest.raises(StartupError, match="models fetch mobilenet-ssd"):
        create("mobilenet-ssd")


def test_aerial_strips_find_what_one_whole_frame_call_finds() -> None:
    """Six row strips of a 1280x720 frame against one call on the whole of it: the same people
    (a box at a strip border may move by a few pixels), scores within 0.1."""
    from drone_agent.vision.detectors.aerial_ssd import AerialConfig, AerialSsdDetector
    from drone_agent.vision.detectors.nms import iou_matrix
    from searchlight.bench.vision import default_data

    files = sorted(default_data().glob("*.jpg"))[:3]
    if not files:
        pytest.skip(f"the aerial development images are not here ({default_data()})")
    whole = AerialSsdDetector(AerialConfig(warm_up=False, threshold=0.3, threads=1))
    whole.run_px = 1280 * 720
    strips = AerialSsdDetector(AerialConfig(warm_up=False, threshold=0.3, threads=1))
    assert len(strips.runs((720, 1280), 1)) == 6
    compared = 0
    for f in files:
        frame = np.asarray(cv2.resize(cv2.imread(str(f)), (1280, 720)), dtype=np.uint8)
        a, b = whole.detect(frame), strips.detect(frame)
        boxes_b = np.array([d.xyxy() for d in b]).reshape(-1, 4)
        iou = iou_matrix(np.array([d.xyxy() for d in a]).reshape(-1, 4), boxes_b)
        for i, d in enumerate(a):
            if d.score < 0.4:
                continue  # near the threshold a small drift may drop it
            j = int(iou[i].argmax())
            assert iou[i, j] > 0.5 and abs(b[j].score - d.score) < 0.1, (f.name, d, b[j])
            compared += 1
    assert compared > 0, "the whole-frame calls found nobody: the comparison proved nothing"
