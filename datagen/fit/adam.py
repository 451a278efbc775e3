"""Adam on a numpy parameter vector, with one learning rate per parameter (groups differ in units)."""

from __future__ import annotations

import numpy as np


class Adam:
    def __init__(
        self, size: int, beta1: float = 0.9, beta2: float = 0.99, eps: float = 1e-8, uniform: bool = False
    ):
        # uniform: one second moment for the whole vector (its largest squared entry), so a smooth gradient
        # gives a smooth step; per-entry scaling would blow up the entries that barely see any gradient.
        self.uniform = uniform
        self.m = np.zeros(size)
        self.v = np.zeros(1 if uniform else size)
        self.beta1, self.beta2, self.eps = beta1, beta2, eps
        self.t = 0

    def step(self, x: np.ndarray, grad: np.ndarray, lr: np.ndarray) -> np.ndarray:
        """One update; `lr` is a scalar or one rate per parameter (the largest step a parameter takes)."""
        self.t += 1
        self.m = self.beta1 * self.m + (1 - self.beta1) * grad
        square = np.max(grad * grad, keepdims=True) if self.uniform and grad.size else grad * grad
        self.v = self.beta2 * self.v + (1 - self.beta2) * square
        m_hat = self.m / (1 - self.beta1**self.t)
        v_hat = self.v / (1 - self.beta2**self.t)
        return x - lr * m_hat / (np.sqrt(v_hat) + self.eps)
