"""Rendering of flexmas_v0 (rgb_array and human, headless)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import render_test

from flexmas_env.envs.render import BeamRenderer, beam_points
from flexmas_env.flexmas_v0 import env, parallel_env


def test_pettingzoo_render_test():
    render_test(env)


def test_beam_points_geometry():
    s = np.linspace(0.0, 1.0, 5)
    x, y = beam_points(s, np.zeros(5), math.pi / 2, gain=3.0)
    np.testing.assert_allclose(x, 0.0, atol=1e-15)
    np.testing.assert_allclose(y, s)
    x, y = beam_points(s, 0.1 * s, 0.0, gain=2.0)
    np.testing.assert_allclose(x, s)
    np.testing.assert_allclose(y, 0.2 * s)


def red_pixels(img):
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return int(np.sum((r > 180) & (g < 80) & (b < 80)))


def test_rgb_array_image_and_trigger_marks():
    e = parallel_env(render_mode="rgb_array", init_deflection=0.05)
    e.reset(seed=0)
    img0 = e.render()
    assert isinstance(img0, np.ndarray) and img0.dtype == np.uint8
    assert img0.ndim == 3 and img0.shape[2] == 3 and img0.shape[0] > 100
    assert red_pixels(img0) == 0  # nothing transmitted yet
    fire = {a: np.array([0.1, 0.1, 1.0, 1.0], np.float32) for a in e.agents}
    e.step(fire)
    img1 = e.render("rgb_array")  # an argument is accepted and ignored (RLlib)
    assert img1.shape == img0.shape
    assert red_pixels(img1) > 50
    quiet = {a: np.array([0.1, 0.1, -1.0, -1.0], np.float32) for a in e.agents}
    e.step(quiet)
    assert red_pixels(e.render()) == 0
    e.close()
    assert e.render().shape == img0.shape  # re-created after close


def test_human_mode_headless_does_not_fail():
    e = parallel_env(render_mode="human", max_cycles=40)
    e.reset(seed=0)
    while e.agents:
        e.step({a: e.action_space(a).sample() for a in e.agents})
    assert e.render() is None
    assert e.render(mode="human") is None
    e.close()


def test_renderer_validates_mode():
    with pytest.raises(ValueError, match="render_mode"):
        BeamRenderer(["a"], [1.0], [0.5], mode="ansi")
