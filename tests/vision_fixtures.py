"""Shared helpers of the vision tests (test_sensor.py, test_vision_modes.py, test_tracker.py, test_image_pixel.py)."""

import numpy as np

from omniform_env.env import FormationBatch
from omniform_env.vision import point_size

EXACT = {"pixel_noise_px": 0.0, "quantization_px": 0.0, "outlier_fraction": 0.0, "dropout": 0.0}
"""A sensor without noise, quantisation, mismatches or drop-outs."""


def features_layout(cfg):
    """(K, numbers per point) of a features observation."""
    return cfg.max_features, point_size(cfg)


def vision_batch(mode="features", num_worlds=1, **sensor):
    """A reset v_formation batch in a vision mode, with ``sensor`` overrides."""
    b = FormationBatch("v_formation", num_worlds, mode, sensor=sensor)
    b.reset(seed=0)
    return b


def drive_sensors(world, sensors, rngs, rng_world, steps, check, events, after_step=None):
    """Reset ``world`` and ``sensors`` (each with its generator in ``rngs``) and step them ``steps`` times.

    Random commands, every seventh step a jump of several floor cells in world 0, and
    every ninth step a partial reset (``events["resets"]`` counts the reset worlds).
    ``check()`` runs before every step and after every reset; ``after_step(t)``, when
    given, after every step.
    """
    import numpy as np

    world.reset(rng_world)
    for sensor, rng in zip(sensors, rngs):
        sensor.reset(rng)
    scale = np.array([world.scenario.v_max, world.scenario.omega_max])
    W = world.num_worlds
    for t in range(steps):
        check()
        u = rng_world.uniform(-1.0, 1.0, (W, world.num_followers, 2)) * scale
        if t % 7 == 3:
            u[0] *= 10.0                             # a jump of several floor cells in one step
        world.step(u)
        if t % 9 == 4:
            mask = rng_world.random(W) < 0.4
            mask[t % W] = True
            world.reset(rng_world, mask)
            for sensor, rng in zip(sensors, rngs):
                sensor.reset(rng, mask)
            events["resets"] += int(mask.sum())
            check()
        if after_step is not None:
            after_step(t)


def reference_image_errors(env, seed, steps):
    """Image errors ``(steps, F)`` of the reference policy on ``env`` from ``reset(seed)``; no follower may end."""
    import numpy as np

    from omniform_env import FeedbackLinearizationPolicy

    obs, _ = env.reset(seed=seed)
    policy = FeedbackLinearizationPolicy(env)
    errors = []
    for _ in range(steps):
        obs, _, term, _, infos = env.step(policy(obs))
        assert not any(term.values())
        errors.append([i["image_error"] for i in infos.values()])
    return np.array(errors)


def pipeline_stream(num_worlds, steps):
    """The ``segmented`` mode's pipeline inputs on the V-formation, driving and turning: ``(update() args,
    scenario)``."""
    b = FormationBatch("v_formation", num_worlds, "segmented")
    stream, update = [], b.obs_model.pipeline.update

    def record(*args):
        stream.append(tuple(np.array(a) for a in args))
        return update(*args)

    b.obs_model.pipeline.update = record
    b.reset(seed=0)
    for t in range(steps):
        a = np.zeros((num_worlds, b.num_followers, 2))
        a[..., 0], a[..., 1] = 0.3, 0.1 * np.sin(0.2 * t)            # driving and turning: the flows change
        b.step(a)
    return stream, b.scenario
