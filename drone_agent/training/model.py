"""The aerial SSDLite in PyTorch: MobileNetV2 up to stride 16, heads on stride 8 and 16 (and 4).

The backbone and the stride-16 head start from the shipped stock SSD (its ONNX weights, batch norm
already folded into the convolutions by the conversion), so fine-tuning begins from COCO/VOC features.
People 10-60 px tall need finer anchors than the stock 30 px ones: the stock model's stride-32
and coarser layers (people over ~100 px) are dropped, which also makes a whole 1280x720 frame
affordable, and a new head reads the stride-8 features (block 6's expansion, 192 channels).

Input and outputs match the stock graph: NHWC float RGB 0..255 in (normalised inside),
``box_encodings`` N x K x 4 (ty, tx, th, tw) and ``class_logits`` N x K x 2 (background, person)
out, anchors layer by layer, row-major over the grid, anchor fastest. Any input whose sides are
multiples of 16 works; the anchors for it come from ``aerial_anchors`` (numpy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as nnf
from torch import Tensor, nn

# (expansion, output channels, stride) of MobileNetV2's bottlenecks 0..13 (the 14th is cut).
BLOCKS: tuple[tuple[int, int, int], ...] = (
    (1, 16, 1),
    (6, 24, 2),
    (6, 24, 1),
    (6, 32, 2),
    (6, 32, 1),
    (6, 32, 1),
    (6, 64, 2),
    (6, 64, 1),
    (6, 64, 1),
    (6, 64, 1),
    (6, 96, 1),
    (6, 96, 1),
    (6, 96, 1),
    (6, 160, 2),
)
ANCHORS_PER_CELL = 3


class TfConv(nn.Conv2d):
    """A 3x3 convolution padded like TensorFlow's SAME: at stride 2 on even sides only bottom/right.

    The pretrained weights were learnt with that padding; symmetric padding would shift every
    feature by half a pixel. Sides are even at every stride-2 layer for inputs that are multiples of
    16, so a constant pad is exact and the ONNX export keeps dynamic height and width.
    """

    def __init__(self, cin: int, cout: int, stride: int, groups: int = 1) -> None:
        super().__init__(cin, cout, 3, stride, padding=0 if stride == 2 else 1, groups=groups)

    def forward(self, x: Tensor) -> Tensor:
        if self.stride[0] == 2:
            # TensorFlow SAME: odd sides pad one each side, even sides one at the end. The export
            # traces a multiple of 16, so the graph holds the even case for every layer.
            ph, pw = 1 - x.shape[2] % 2, 1 - x.shape[3] % 2
            x = nnf.pad(x, (1 - pw, 1, 1 - ph, 1))
        return super().forward(x)


class Bottleneck(nn.Module):
    def __init__(self, cin: int, expansion: int, cout: int, stride: int) -> None:
        super().__init__()
        mid = cin * expansion
        self.expand: nn.Conv2d | None = nn.Conv2d(cin, mid, 1) if expansion != 1 else None
        self.depthwise: nn.Conv2d = TfConv(mid, mid, stride, groups=mid)
        self.project: nn.Conv2d = nn.Conv2d(mid, cout, 1)
        self.residual = stride == 1 and cin == cout

    def expanded(self, x: Tensor) -> Tensor:
        return nnf.relu6(self.expand(x)) if self.expand is not None else x

    def rest(self, x: Tensor, e: Tensor) -> Tensor:
        y: Tensor = self.project(nnf.relu6(self.depthwise(e)))
        return x + y if self.residual else y

    def forward(self, x: Tensor) -> Tensor:
        return self.rest(x, self.expanded(x))


class SsdliteHead(nn.Module):
    """SSDLite box predictor: depthwise 3x3 + ReLU6 + pointwise, one branch for classes, one for boxes."""

    def __init__(self, cin: int, anchors: int) -> None:
        super().__init__()
        self.cls_dw = nn.Conv2d(cin, cin, 3, padding=1, groups=cin)
        self.cls_pw = nn.Conv2d(cin, anchors * 2, 1)
        self.box_dw = nn.Conv2d(cin, cin, 3, padding=1, groups=cin)
        self.box_pw = nn.Conv2d(cin, anchors * 4, 1)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        n = x.shape[0]
        cls = self.cls_pw(nnf.relu6(self.cls_dw(x))).permute(0, 2, 3, 1).reshape(n, -1, 2)
        box = self.box_pw(nnf.relu6(self.box_dw(x))).permute(0, 2, 3, 1).reshape(n, -1, 4)
        return box, cls


class AerialSsd(nn.Module):
    """MobileNetV2-SSDLite for small people: heads at stride 8 (192 ch) and 16 (576 ch).

    With ``context``, the stride-8 head also sees the stride-16 features (block 12's output, 96
    channels, 1x1 to 192, upsampled 2x and added: one top-down step of an FPN). A 15 px person
    fills one stride-8 cell; whether it stands on a road or is a pole's shadow is decided by what
    lies around it, which the stride-16 features have seen. The lateral convolution starts at zero,
    so training starts from the two-head model. It costs about 66 M multiply-adds at 1280x720.

    With ``fine`` (and ``context``), a third head reads stride 4 (block 3's expansion, 144
    channels) plus the stride-8 features it is fed, 1x1 to 144 and upsampled 2x: the P2 level of an
    FPN, where a person 8-16 px tall covers two to four cells instead of one. Its lateral starts at
    zero and its classifier at "background", so a two-head model's weights are a valid start.
    """

    def __init__(self, context: bool = False, fine: bool = False) -> None:
        super().__init__()
        self.stem = TfConv(3, 32, 2)
        blocks: list[Bottleneck] = []
        cin = 32
        for t, c, s in BLOCKS:
            blocks.append(Bottleneck(cin, t, c, s))
            cin = c
        self.blocks = nn.ModuleList(blocks)
        self.bottlenecks: tuple[Bottleneck, ...] = tuple(blocks)
        """The same modules as ``blocks``, typed (a ModuleList yields plain Modules)."""
        self.head8 = SsdliteHead(192, ANCHORS_PER_CELL)
        self.head16 = SsdliteHead(576, ANCHORS_PER_CELL)
        self.lateral: nn.Conv2d | None = nn.Conv2d(96, 192, 1) if context else None
        if fine and not context:
            raise ValueError("the stride-4 head needs the context step (it reads the stride-8 sum)")
        self.head4: SsdliteHead | None = SsdliteHead(144, ANCHORS_PER_CELL) if fine else None
        self.lateral4: nn.Conv2d | None = nn.Conv2d(192, 144, 1) if fine else None
        for lateral in (self.lateral, self.lateral4):
            if lateral is not None:
                nn.init.zeros_(lateral.weight)
                assert lateral.bias is not None
                nn.init.zeros_(lateral.bias)
        # New heads start out saying "background" everywhere (prior 1 %), so the first steps are
        # not swamped by their random false alarms.
        for head in (self.head8, self.head4):
            if head is not None:
                _init_new_head(head)

    def forward(self, image_nhwc: Tensor) -> tuple[Tensor, Tensor]:
        x = image_nhwc.permute(0, 3, 1, 2) * (2.0 / 255.0) - 1.0
        x = nnf.relu6(self.stem(x))
        feats: list[Tensor] = []
        f4: Tensor | None = None
        for i, block in enumerate(self.bottlenecks):
            e = block.expanded(x)
            if i == 3 and self.head4 is not None:
                f4 = e  # stride 4, before block 3's stride-2 depthwise
            if i == 6:
                feats.append(e)  # stride 8, before block 6's stride-2 depthwise
            if i == 13:
                feats.append(e)  # stride 16, before block 13's stride-2 depthwise
                break
            x = block.rest(x, e)
        f8 = feats[0]
        if self.lateral is not None:
            # Input sides are multiples of 16, so the stride-8 grid is exactly twice the stride-16 one.
            f8 = f8 + nnf.interpolate(self.lateral(x), scale_factor=2.0, mode="nearest")
        b8, c8 = self.head8(f8)
        b16, c16 = self.head16(feats[1])
        boxes, logits = [b8, b16], [c8, c16]
        if self.head4 is not None and self.lateral4 is not None and f4 is not None:
            b4, c4 = self.head4(f4 + nnf.interpolate(self.lateral4(f8), scale_factor=2.0, mode="nearest"))
            boxes.insert(0, b4)
            logits.insert(0, c4)
        return torch.cat(boxes, dim=1), torch.cat(logits, dim=1)

    def frozen_prefix(self) -> list[nn.Module]:
        """The stem and the blocks at strides 2-4 plus the first at stride 8: generic edges and
        blobs, and the costliest layers to back-propagate on a CPU. With the stride-4 head, the
        blocks that make its features (2 and 3) learn too."""
        return [self.stem, *self.blocks[: 2 if self.head4 is not None else 4]]

    def new_modules(self) -> tuple[str, ...]:
        """Prefixes of the parameters a two-head model's file does not hold."""
        return ("head4.", "lateral4.") if self.head4 is not None else ()


def _init_new_head(head: SsdliteHead) -> None:
    nn.init.normal_(head.cls_pw.weight, std=0.01)
    nn.init.normal_(head.box_pw.weight, std=0.01)
    assert head.cls_pw.bias is not None and head.box_pw.bias is not None
    nn.init.constant_(head.cls_pw.bias, 0.0)
    head.cls_pw.bias.data[1::2] = float(np.log(0.01 / 0.99))
    nn.init.zeros_(head.box_pw.bias)


def _onnx_weights(path: Path) -> dict[str, np.ndarray]:
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(path)).graph
    inits = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    out: dict[str, np.ndarray] = {}
    for node in graph.node:
        if node.op_type != "Conv":
            continue
        out[node.name + ":w"] = inits[node.input[1]]
        if len(node.input) > 2:
            out[node.name + ":b"] = inits[node.input[2]]
    return out


def load_stock_weights(model: AerialSsd, onnx_path: Path) -> int:
    """Copy the stock SSD's backbone and its first box predictor into ``model``; returns tensors set."""
    w = _onnx_weights(onnx_path)
    fe = "FeatureExtractor/MobilenetV2/"
    pairs: list[tuple[nn.Conv2d, str]] = [(model.stem, fe + "Conv/Conv2D")]
    for i, block in enumerate(model.bottlenecks):
        name = fe + ("expanded_conv" if i == 0 else f"expanded_conv_{i}")
        if block.expand is not None:
            pairs.append((block.expand, f"{name}/expand/Conv2D"))
        pairs.append((block.depthwise, f"{name}/depthwise/depthwise"))
        pairs.append((block.project, f"{name}/project/Conv2D"))
    p = "BoxPredictor_0/"
    pairs += [
        (model.head16.cls_dw, p + "ClassPredictor_depthwise/depthwise"),
        (model.head16.cls_pw, p + "ClassPredictor/BiasAdd"),
        (model.head16.box_dw, p + "BoxEncodingPredictor_depthwise/depthwise"),
        (model.head16.box_pw, p + "BoxEncodingPredictor/BiasAdd"),
    ]
    n = 0
    with torch.no_grad():
        for conv, key in pairs:
            weight = torch.from_numpy(w[key + ":w"].copy())
            if tuple(weight.shape) != tuple(conv.weight.shape):
                raise ValueError(f"{key}: shape {tuple(weight.shape)} != {tuple(conv.weight.shape)}")
            conv.weight.copy_(weight)
            n += 1
            if conv.bias is not None:
                bias = w.get(key + ":b")
                conv.bias.copy_(
                    torch.from_numpy(bias.copy()) if bias is not None else torch.zeros_like(conv.bias)
                )
                n += 1
    return n


NOT_IN_GRAPH = ("blocks.13.depthwise.", "blocks.13.project.")
"""Parameters the forward pass never reaches (block 13 is cut after its expansion), so an export
holds no initializer for them."""


def graph_keys(model: AerialSsd) -> set[str]:
    """The state_dict keys an ONNX export of ``model`` holds as initializers."""
    return {k for k in model.state_dict() if not k.startswith(NOT_IN_GRAPH)}


def load_onnx_weights(model: AerialSsd, onnx_path: Path) -> int:
    """Set ``model``'s weights from an ONNX file that ``export_onnx`` wrote (its initializers are
    named like the state_dict), to continue training from a shipped model; returns tensors set.

    Refuses, naming what differs, a file whose initializer names or shapes do not match this
    network (the other head variant, a quantised model, another network) or that holds
    non-finite weights; nothing is changed then.
    """
    import onnx
    from google.protobuf.message import DecodeError  # type: ignore[import-untyped]  # no stubs installed
    from onnx import numpy_helper

    from searchlight.errors import StartupError

    try:
        graph = onnx.load(str(onnx_path)).graph
    except (OSError, DecodeError) as e:
        raise StartupError(f"--init-from {onnx_path}: cannot read it as ONNX ({e})") from e
    inits = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    state = model.state_dict()
    want = graph_keys(model)
    if model.new_modules() and not any(k.startswith(model.new_modules()) for k in inits):
        # A two-head model continued with the stride-4 head: that head starts fresh.
        want = {k for k in want if not k.startswith(model.new_modules())}
    missing, extra = sorted(want - set(inits)), sorted(set(inits) - want)
    if missing or extra:

        def few(names: list[str]) -> str:
            return ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")

        parts = ([f"missing {few(missing)}"] if missing else []) + (
            [f"unexpected {few(extra)}"] if extra else []
        )
        raise StartupError(
            f"--init-from {onnx_path}: its weights are not this network's ({'; '.join(parts)}); "
            "give an fp32 model exported by `models train` with the same head (--no-context or not)"
        )
    for k in sorted(want):
        a = inits[k]
        if tuple(a.shape) != tuple(state[k].shape):
            raise StartupError(
                f"--init-from {onnx_path}: {k} has shape {tuple(a.shape)}, "
                f"this network {tuple(state[k].shape)}"
            )
        if not np.issubdtype(a.dtype, np.floating) or not np.isfinite(a).all():
            raise StartupError(f"--init-from {onnx_path}: {k} is not finite floating point ({a.dtype})")
    with torch.no_grad():
        for k in want:
            state[k].copy_(torch.from_numpy(np.array(inits[k], dtype=np.float32)))
    return len(want)
