"""Dense alignment of two images by a homography that maximizes their enhanced
correlation coefficient (ECC, Evangelidis & Psarakis 2008), in its inverse
compositional form (Baker & Matthews 2004).

OpenCV's ``findTransformECC`` is the forward additive form: every iteration warps the
image's gradients and recomputes the Jacobian and Hessian from them.  The inverse
compositional form takes them once per alignment, and an iteration is one warp and a
few products over the pixels: a third of the cost, for alignments that start within a
pixel or two of the answer (a tracked frame's; docs/decisions.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["ecc_homography"]

Array = NDArray[np.floating]
Image = NDArray[np.uint8] | NDArray[np.float32]


def ecc_homography(template: Image, image: Image, mask: NDArray[np.uint8], warp: Array,
                   iterations: int, eps: float = 1e-5, blur: int = 5) -> tuple[float, Array] | None:
    """The homography ``H`` (template pixels to image pixels, from ``warp``) with which
    ``image(H x)`` correlates best with ``template(x)`` over the template's pixels where
    ``mask`` is set, and that correlation; None where the images do not correlate or the
    template has too little texture.  Both images are smoothed by a Gaussian of
    ``blur`` px first; iterations stop after ``iterations`` or once the correlation grows
    by less than ``eps``.  The correlation is ECC's: zero-mean and normalized, so gain and
    offset between the images do not matter.  Image pixels warped from outside it take
    the value at its border."""
    t = cv2.GaussianBlur(template.astype(np.float32), (blur, blur), 0)
    im = cv2.GaussianBlur(image.astype(np.float32), (blur, blur), 0)
    h = warp.astype(np.float64) / warp[2, 2]
    steer = _Steering.of(t, mask)
    if steer is None:
        return None
    rho = -np.inf
    for _ in range(iterations):
        found = steer.update(_warped(im, h).ravel())
        if found is None:
            return None
        last, (rho, step) = rho, found
        h = h @ np.linalg.inv(step)
        h /= h[2, 2]
        if not np.isfinite(h).all():
            return None
        if rho - last < eps:
            break
    return rho, h


@dataclass(frozen=True)
class _Steering:
    """What every iteration of one alignment shares: the steepest-descent images (8,
    pixels), the inverse of their Hessian, the mask and the template, zero-mean."""

    sd: NDArray[np.float32]
    hinv: Array
    m: NDArray[np.float32]
    n: float
    tz: NDArray[np.float32]
    tt: float
    tp: Array
    t_proj: float

    @classmethod
    def of(cls, t: NDArray[np.float32], mask: NDArray[np.uint8]) -> _Steering | None:
        """The steering of template ``t`` over ``mask``; None where the mask holds too few
        pixels or the template's gradients do not fix a homography."""
        m = (mask > 0).astype(np.float32)
        n = float(m.sum())
        if n < 64:
            return None
        sd = _steepest_descent(t, m)
        mu = sd.sum(axis=1, dtype=np.float64) / n
        hess = (sd @ sd.T).astype(np.float64) - n * np.outer(mu, mu)
        try:
            hinv = np.linalg.inv(hess)
        except np.linalg.LinAlgError:
            return None
        m = m.ravel()
        tz = (t.ravel() - float(t.ravel() @ m) / n) * m
        tp = (sd @ tz).astype(np.float64)
        return cls(sd, hinv, m, n, tz, float(tz @ tz), tp, float(tp @ hinv @ tp))

    def update(self, w: NDArray[np.float32]) -> tuple[float, Array] | None:
        """The correlation of the warped image ``w`` (raveled) with the template, and the
        step of the warp that ECC takes from it (a homography, to be inverted and
        composed); None where they do not correlate."""
        iz = (w - float(w @ self.m) / self.n) * self.m
        it, ii = float(iz @ self.tz), float(iz @ iz)
        if not (it > 0 and ii > 0):
            return None
        ip = (self.sd @ iz).astype(np.float64)
        denominator = it - float(ip @ self.hinv @ self.tp)
        if denominator <= 0:
            return None
        gain = (self.tt - self.t_proj) / denominator  # ECC's: the image on the template's scale
        dp = self.hinv @ (gain * ip - self.tp)
        step = np.array([[1 + dp[0], dp[1], dp[2]], [dp[3], 1 + dp[4], dp[5]], [dp[6], dp[7], 1.0]])
        return it / np.sqrt(ii * self.tt), step


def _warped(im: NDArray[np.float32], h: Array) -> NDArray[np.float32]:
    """``im`` sampled at ``h x`` for every pixel ``x`` of an image its size (bilinear;
    outside it, its border's value)."""
    return cv2.warpPerspective(im, h, (im.shape[1], im.shape[0]),
                               flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_REPLICATE)


def _steepest_descent(t: NDArray[np.float32], m: NDArray[np.float32]) -> NDArray[np.float32]:
    """The template's steepest-descent images for the 8 homography parameters, masked,
    one row each (8, pixels): its gradient times the warp's Jacobian at the identity."""
    hh, ww = t.shape
    gx = cv2.Sobel(t, cv2.CV_32F, 1, 0, ksize=3, scale=0.125) * m
    gy = cv2.Sobel(t, cv2.CV_32F, 0, 1, ksize=3, scale=0.125) * m
    x = np.arange(ww, dtype=np.float32)[None, :]
    y = np.arange(hh, dtype=np.float32)[:, None]
    sd = np.empty((8, hh, ww), np.float32)
    np.multiply(gx, x, out=sd[0])
    np.multiply(gx, y, out=sd[1])
    sd[2] = gx
    np.multiply(gy, x, out=sd[3])
    np.multiply(gy, y, out=sd[4])
    sd[5] = gy
    radial = sd[0] + sd[4]
    np.multiply(radial, -x, out=sd[6])
    np.multiply(radial, -y, out=sd[7])
    return sd.reshape(8, -1)
