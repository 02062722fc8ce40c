"""Camera images the way Octo's LIBERO fine-tuning data showed them: rendered at the stored size, optionally
JPEG round-tripped, then resized to the model's input with TF's antialiased Lanczos-3 (numpy only).

The LIBERO fine-tuning data (OpenVLA's re-rendered "modified_libero_rlds") store both cameras as 256² JPEGs;
Octo's loader decodes them and resizes each to the model's input size with dlimp's ``resize_image``:
``tf.image.resize(image, size, method="lanczos3", antialias=True)``, rounded and clipped to uint8
(kvablack/dlimp: dlimp/utils.py; octo-models/octo: octo/data/obs_transforms.py). `resize_lanczos3` reproduces
TensorFlow's ``scale_and_translate`` kernel (tensorflow/core/kernels/image/scale_and_translate_op.cc,
sampling_kernels.h) in float32, so no TensorFlow is needed at run time; tests/test_octo_images.py measures the
residual against TensorFlow where it is installed.
"""

from __future__ import annotations

import functools
import io

import numpy as np

from vvlaps.errors import ConfigError

# The size the LIBERO fine-tuning datasets stored both cameras at (OpenVLA's modified_libero_rlds, rendered with
# camera_heights = camera_widths = 256; the public VLAPS env config's ``resolution: 256``).
DATASET_IMAGE_SIZE = 256
LANCZOS_RADIUS = 3.0
_PI = 3.14159265359  # the constant TF's LanczosKernelFunc uses, not math.pi: the weights are TF's to the ulp


def _lanczos(x: np.ndarray) -> np.ndarray:
    """TF's LanczosKernelFunc(radius 3) on float32 |x|: 1 near 0, 0 beyond the radius."""
    x = np.abs(x).astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (
            np.float32(LANCZOS_RADIUS)
            * np.sin(np.float32(_PI) * x)
            * np.sin(np.float32(_PI) * x / np.float32(LANCZOS_RADIUS))
            / (np.float32(_PI * _PI) * x * x)
        )
    w = np.where(x <= 1e-3, np.float32(1.0), w)
    return np.where(x > LANCZOS_RADIUS, np.float32(0.0), w).astype(np.float32)


@functools.cache
def lanczos_weights(in_size: int, out_size: int) -> np.ndarray:
    """float32[out_size, in_size]: TF's antialiased Lanczos-3 resampling matrix along one axis.

    As in TF's ComputeSpansCore: output pixel x samples the input at (x + 0.5) / scale; when downsampling the
    kernel is stretched by 1 / scale (antialiasing); the span is clamped to the image and its weights are
    normalised to sum to 1.
    """
    inv_scale = np.float32(1.0) / (np.float32(out_size) / np.float32(in_size))
    kernel_scale = max(inv_scale, np.float32(1.0))
    reach = np.float32(LANCZOS_RADIUS) * kernel_scale
    out = np.zeros((out_size, in_size), np.float32)
    for x in range(out_size):
        sample = (np.float32(x) + np.float32(0.5)) * inv_scale
        start = min(max(int(np.ceil(sample - reach - np.float32(0.5))), 0), in_size - 1)
        end = min(max(int(np.floor(sample + reach - np.float32(0.5))), 0), in_size - 1) + 1
        src = np.arange(start, end, dtype=np.float32)
        w = _lanczos((src + np.float32(0.5) - sample) / kernel_scale)
        total = np.float32(w.sum(dtype=np.float32))
        if abs(total) >= 1000.0 * np.finfo(np.float32).tiny:
            out[x, start:end] = w * (np.float32(1.0) / total)
    return out


def resize_lanczos3(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """uint8[h, w, 3] -> uint8[height, width, 3] as dlimp's ``resize_image`` computes it (round, clip)."""
    if image.shape[:2] == (height, width):
        return image
    rows = lanczos_weights(image.shape[0], height)
    cols = lanczos_weights(image.shape[1], width)
    h_in, _, channels = image.shape
    # Along each row first, then along each column, as TF's GatherSpans does (float32 throughout).
    x = np.matmul(image.astype(np.float32).transpose(0, 2, 1), cols.T)  # (h_in, C, width)
    x = np.matmul(rows, x.reshape(h_in, channels * width)).reshape(height, channels, width)
    return np.clip(np.round(x.transpose(0, 2, 1)), 0, 255).astype(np.uint8)


def jpeg_round_trip(image: np.ndarray, quality: int) -> np.ndarray:
    """Encode ``image`` as a JPEG of ``quality`` and decode it as TensorFlow does: the same pixels as
    ``tf.io.decode_jpeg(tf.io.encode_jpeg(image, quality=quality))`` (measured equal on LIBERO renders).

    Pillow's encoder (4:2:0 chroma, as TF's) writes the same coefficients as TF's; TF decodes with libjpeg-turbo's
    fast integer IDCT and fancy upsampling, which Pillow cannot select (its ISLOW decode is 1.2 grey levels per
    pixel off), so simplejpeg decodes with exactly those two settings.
    """
    import simplejpeg
    from PIL import Image  # Pillow comes with imageio and robosuite

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="JPEG", quality=int(quality))
    return simplejpeg.decode_jpeg(buf.getvalue(), colorspace="RGB", fastdct=True, fastupsample=False)


def check_jpeg_quality(quality: int | None) -> int | None:
    if quality is not None and not 1 <= int(quality) <= 100:
        raise ConfigError(f"bad JPEG quality {quality}", "write jpeg=Q with 1 <= Q <= 100, or leave it out (off)")
    return None if quality is None else int(quality)
