"""SAM as a mask expander: an encoder + decoder ONNX pair run with onnxruntime.

Two export layouts are supported (``variant``; "auto" tells them apart by the decoder's input names):

``efficientvit`` (EfficientViT-SAM's ``deployment/onnx`` exporters; the paper uses EfficientViT-SAM-L0)
    encoder: one input (1, 3, S, S), S = 512 for L0-L2 and 1024 for XL0/XL1 -> ``image_embeddings``
    (1, 256, 64, 64); decoder: ``image_embeddings``, ``point_coords`` (B, N, 2), ``point_labels``
    (B, N) -> ``masks`` (B, M, 256, 256) low-resolution logits, ``iou_predictions`` (B, M).
``sam`` (segment-anything's ``scripts/export_onnx_model.py`` decoder, with any encoder export of
    the (1, 3, 1024, 1024) input)
    decoder: ``image_embeddings``, ``point_coords`` (1, N, 2), ``point_labels`` (1, N),
    ``mask_input`` (1, 1, 256, 256), ``has_mask_input`` (1,), ``orig_im_size`` (2,) -> ``masks``
    (1, M, H, W) logits at the image size, ``iou_predictions`` (1, M), ``low_res_masks``.

Both take prompts in the frame of the image resized so that its long side is 1024 (``prompt_size``),
label 1 = foreground (-1 = padding point, which the original SAM export wants after point prompts).
The encoder input is the image resized to long side S, normalised with the ImageNet mean/std (0-255
scale) and zero-padded at the bottom/right. The image embedding is computed once per image and cached.

How the prompts become one mask (``prompts``; the paper does not say, docs/methods.md):

``joint`` (the default)
    one query holding every prompt as a foreground point; its best-IoU mask is the mask.
``union``
    every prompt its own single-point query (run in batches of ``batch_size`` where the decoder's
    batch axis is dynamic); the best-IoU mask of each is kept and all are united. With tau = 10 %
    of ~4800 cells that is ~480 masks whose union can cover most of the image.
``clusters``
    the prompts split into ``clusters`` groups by k-means on their pixel positions (seeded: the same
    prompts give the same groups), one query per group (shorter groups padded with label -1 points,
    which SAM's prompt encoder ignores); the groups' best-IoU masks are united.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from scrbench.defaults import SAM_DECODER_ENV, SAM_ENCODER_ENV
from scrbench.errors import DataError, ScrbenchError
from scrbench.methods.egfs.expanders.base import EXPANDERS, ImageCache, MaskExpander, to_rgb

PIXEL_MEAN = np.array([123.675, 116.28, 103.53], dtype=np.float32)
PIXEL_STD = np.array([58.395, 57.12, 57.375], dtype=np.float32)

DECODER_INPUTS = {
    "efficientvit": ("image_embeddings", "point_coords", "point_labels"),
    "sam": ("image_embeddings", "point_coords", "point_labels", "mask_input", "has_mask_input",
            "orig_im_size"),
}
DEFAULT_ENCODER_SIZE = {"efficientvit": 512, "sam": 1024}
#: How prompts are combined into queries (module docstring); the first is the default.
PROMPT_MODES = ("joint", "union", "clusters")
#: k-means of ``clusters``: OpenCV's, 10 k-means++ attempts, a fixed seed.
CLUSTER_SEED = 0


def _expected_text() -> str:
    return "; ".join(f"{v}: {', '.join(names)}" for v, names in DECODER_INPUTS.items())


def _session(path: Path, providers: list[str], what: str) -> Any:
    # lazy: loads onnxruntime ~0.7 s (cold); not every user of this module needs it
    import onnxruntime as ort

    if not path.is_file():
        raise DataError(path, f"SAM {what} model not found")
    try:
        options = ort.SessionOptions()
        options.log_severity_level = 3
        return ort.InferenceSession(str(path), options, providers=providers)
    except Exception as exc:  # onnxruntime raises several unrelated exception types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DataError(path, f"cannot load the SAM {what} as ONNX: {first}") from None


def _providers(device: str | None) -> list[str]:
    # lazy: loads onnxruntime ~0.7 s (cold); not every user of this module needs it
    import onnxruntime as ort

    available = ort.get_available_providers()
    if device is not None and str(device).startswith("cuda") and "CUDAExecutionProvider" in available:
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


@EXPANDERS.register("sam-onnx")
class SamOnnxExpander(MaskExpander):
    """SAM / EfficientViT-SAM through onnxruntime. ``encoder``/``decoder`` default to the environment
    variables ``SCRBENCH_SAM_ENCODER`` / ``SCRBENCH_SAM_DECODER``."""

    name = "sam-onnx"

    def __init__(self, encoder: str | Path | None = None, decoder: str | Path | None = None,
                 variant: str = "auto", device: str | None = None, batch_size: int = 64,
                 max_prompts: int | None = None, mask_threshold: float = 0.0,
                 encoder_size: int | None = None, prompt_size: int = 1024, cache_size: int = 4,
                 prompts: str = PROMPT_MODES[0], clusters: int = 8):
        encoder = encoder or os.environ.get(SAM_ENCODER_ENV)
        decoder = decoder or os.environ.get(SAM_DECODER_ENV)
        if not encoder or not decoder:
            raise ScrbenchError("mask expander 'sam-onnx' needs encoder= and decoder= ONNX files "
                                "(or SCRBENCH_SAM_ENCODER / SCRBENCH_SAM_DECODER)")
        self.encoder_path, self.decoder_path = Path(encoder), Path(decoder)
        providers = _providers(device)
        self._encoder = _session(self.encoder_path, providers, "encoder")
        self._decoder = _session(self.decoder_path, providers, "decoder")
        self.variant = self._detect_variant(variant)
        self.batch_size = max(1, int(batch_size))
        self.max_prompts = None if max_prompts is None else max(1, int(max_prompts))
        self.mask_threshold = float(mask_threshold)
        self.prompt_size = int(prompt_size)
        if prompts not in PROMPT_MODES:
            raise ScrbenchError(f"sam-onnx: unknown prompts mode {prompts!r}; known: {', '.join(PROMPT_MODES)}")
        if int(clusters) < 1:
            raise ScrbenchError(f"sam-onnx: clusters must be >= 1, got {clusters}")
        self.prompts, self.clusters = prompts, int(clusters)
        self._check_encoder(encoder_size)
        self._cache = ImageCache(cache_size)
        self.encoder_runs = 0
        self.decoder_runs = 0

    # -- model checks ------------------------------------------------------------------------------
    def _detect_variant(self, variant: str) -> str:
        names = tuple(i.name for i in self._decoder.get_inputs())
        matches = [v for v, need in DECODER_INPUTS.items() if set(need) == set(names)]
        if variant == "auto":
            if not matches:
                raise DataError(self.decoder_path, f"decoder inputs ({', '.join(names)}) match no supported "
                                f"SAM export; expected {_expected_text()}")
            variant = matches[0]
        elif variant not in DECODER_INPUTS:
            raise ScrbenchError(f"sam-onnx: unknown variant {variant!r}; known: auto, "
                                f"{', '.join(DECODER_INPUTS)}")
        elif variant not in matches:
            raise DataError(self.decoder_path, f"decoder inputs ({', '.join(names)}) are not the {variant} "
                            f"export's; expected {variant}: {', '.join(DECODER_INPUTS[variant])}")
        outputs = {o.name: o for o in self._decoder.get_outputs()}
        if "masks" not in outputs or "iou_predictions" not in outputs:
            raise DataError(self.decoder_path, f"decoder outputs ({', '.join(outputs)}) lack masks and "
                            "iou_predictions")
        coords = next(i for i in self._decoder.get_inputs() if i.name == "point_coords")
        self._batched = not (isinstance(coords.shape[0], int) and coords.shape[0] == 1)
        return variant

    def _check_encoder(self, encoder_size: int | None) -> None:
        inputs = self._encoder.get_inputs()
        shape = inputs[0].shape if len(inputs) == 1 else None
        if shape is None or len(shape) != 4 or shape[1] not in (3, "3"):
            got = ", ".join(f"{i.name}{tuple(i.shape)}" for i in inputs)
            raise DataError(self.encoder_path, f"encoder inputs ({got}) are not one (1, 3, S, S) image "
                            "input; expected e.g. input_image (1, 3, 512, 512)")
        self._encoder_input = inputs[0].name
        static = [s for s in shape[2:] if isinstance(s, int)]
        self.encoder_size = int(encoder_size or (static[0] if static else DEFAULT_ENCODER_SIZE[self.variant]))
        names = [o.name for o in self._encoder.get_outputs()]
        self._embedding_output = "image_embeddings" if "image_embeddings" in names else names[0]

    # -- inference ---------------------------------------------------------------------------------
    def embed(self, image: np.ndarray) -> np.ndarray:
        """The image embedding (1, C, h, w), from the cache when this image was embedded before."""
        key = self._cache.key(image)
        emb = self._cache.get(key)
        if emb is None:
            emb = self._run_encoder(to_rgb(image))
            self._cache.put(key, emb)
        return emb

    def _run_encoder(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        s = self.encoder_size / max(h, w)
        nh, nw = int(h * s + 0.5), int(w * s + 0.5)
        resized = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR).astype(np.float32)
        x = np.zeros((self.encoder_size, self.encoder_size, 3), dtype=np.float32)
        x[:nh, :nw] = (resized - PIXEL_MEAN) / PIXEL_STD
        x = np.ascontiguousarray(x.transpose(2, 0, 1)[None])
        self.encoder_runs += 1
        out = self._encoder.run([self._embedding_output], {self._encoder_input: x})[0]
        if out.ndim != 4 or out.shape[0] != 1:
            raise DataError(self.encoder_path, f"encoder output has shape {out.shape}, expected (1, C, h, w)")
        return out.astype(np.float32, copy=False)

    def _expand(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        if self.max_prompts is not None and len(points) > self.max_prompts:
            # Prompts come sorted by error (best first); keep an even spread of that order.
            points = points[np.linspace(0, len(points) - 1, self.max_prompts).round().astype(int)]
        emb = self.embed(image)
        h, w = image.shape[:2]
        scale = self.prompt_size / max(h, w)
        coords = (points * scale).astype(np.float32)
        queries, labels = self._queries(coords)
        mask = np.zeros((h, w), dtype=bool)
        step = self.batch_size if self._batched else 1
        for start in range(0, len(queries), step):
            logits = self._decode(emb, queries[start:start + step], (h, w), labels[start:start + step])
            mask |= (logits > self.mask_threshold).any(axis=0)
        return mask

    def _queries(self, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The decoder's queries (Q, N, 2) and point labels (Q, N) for the prompts (P, 2), by mode."""
        if self.prompts == "union":
            return coords[:, None, :], np.ones((len(coords), 1), np.float32)
        if self.prompts == "joint" or len(coords) <= 1:
            return coords[None], np.ones((1, len(coords)), np.float32)
        k = min(self.clusters, len(coords))
        cv2.setRNGSeed(CLUSTER_SEED)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 0.1)
        _, assigned, _ = cv2.kmeans(coords, k, None, criteria, 10, cv2.KMEANS_PP_CENTERS)
        groups = [coords[assigned.ravel() == g] for g in range(k)]
        groups = [g for g in groups if len(g)]  # (each group keeps the prompts' order: best first)
        n = max(len(g) for g in groups)
        queries = np.zeros((len(groups), n, 2), np.float32)
        labels = -np.ones((len(groups), n), np.float32)  # -1: a padding point, not a prompt
        for i, g in enumerate(groups):
            queries[i, :len(g)], labels[i, :len(g)] = g, 1.0
        return queries, labels

    def _decode(self, emb: np.ndarray, pts: np.ndarray, size: tuple[int, int],
                labels: np.ndarray | None = None) -> np.ndarray:
        """Best-IoU mask logits (B, H, W) for B queries of points (B, N, 2) with labels (B, N)
        (1 = foreground, -1 = padding; default all foreground)."""
        if pts.ndim == 2:  # (B, 2): one point per query
            pts = pts[:, None, :]
        b = len(pts)
        labels = np.ones(pts.shape[:2], np.float32) if labels is None else labels.astype(np.float32)
        feed: dict[str, np.ndarray] = {"image_embeddings": emb}
        if self.variant == "sam":
            # The original export expects a padding point after point-only prompts.
            pts = np.concatenate([pts, np.zeros((b, 1, 2), np.float32)], axis=1)
            labels = np.concatenate([labels, -np.ones((b, 1), np.float32)], axis=1)
            feed.update(mask_input=np.zeros((1, 1, 256, 256), np.float32),
                        has_mask_input=np.zeros(1, np.float32),
                        orig_im_size=np.array(size, dtype=np.float32))
        feed.update(point_coords=np.ascontiguousarray(pts), point_labels=labels)
        self.decoder_runs += 1
        masks, iou = self._decoder.run(["masks", "iou_predictions"], feed)
        if masks.ndim != 4 or masks.shape[0] != b or iou.shape[:2] != masks.shape[:2]:
            raise DataError(self.decoder_path, f"decoder returned masks {masks.shape} and iou_predictions "
                            f"{iou.shape} for {b} queries; expected (B, M, h, w) and (B, M)")
        best = masks[np.arange(b), np.argmax(iou.reshape(b, -1), axis=1)]  # (B, h, w)
        if best.shape[1:] == size:
            return best
        return np.stack([self._upscale(m, size) for m in best])

    def _upscale(self, low: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Low-resolution logits cover the padded square prompt frame: crop the image's part, resize."""
        h, w = size
        side = low.shape[0]
        scale = self.prompt_size / max(h, w)
        ch = max(1, min(side, round(int(h * scale + 0.5) * side / self.prompt_size)))
        cw = max(1, min(side, round(int(w * scale + 0.5) * side / self.prompt_size)))
        return cv2.resize(np.ascontiguousarray(low[:ch, :cw]), (w, h), interpolation=cv2.INTER_LINEAR)

    def clear_cache(self) -> None:
        self._cache.clear()
