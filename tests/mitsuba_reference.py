"""Independent references computed with Mitsuba's own integrators (tests only)."""

from __future__ import annotations

import numpy as np


def sensor_for(camera):
    """A Mitsuba perspective sensor that samples exactly our pixel centres."""
    import mitsuba as mi

    to_world = camera.camera_to_world @ np.diag([-1.0, 1.0, -1.0, 1.0])  # OpenGL -> Mitsuba frame
    return mi.load_dict({
        "type": "perspective", "fov": camera.fov_y, "fov_axis": "y",
        "near_clip": camera.near, "far_clip": camera.far,
        "to_world": mi.ScalarTransform4f(to_world.tolist()),
        "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                 "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
    })


def aov_buffers(scene, camera) -> dict[str, np.ndarray]:
    """World-space position, shading normal and hit mask from Mitsuba's ``aov`` integrator."""
    import mitsuba as mi

    integrator = mi.load_dict({"type": "aov", "aovs": "pp:position,nn:sh_normal,dd:depth"})
    image = np.array(mi.render(scene, sensor=sensor_for(camera), integrator=integrator, spp=1))
    names = list(integrator.aov_names())
    channels = image.shape[-1]
    names = names[-channels:] if len(names) >= channels else names
    index = {name: i for i, name in enumerate(names)}

    def take(*keys):
        return np.stack([image[..., index[k]] for k in keys], axis=-1)

    return {"position": take("pp.X", "pp.Y", "pp.Z"), "normal": take("nn.X", "nn.Y", "nn.Z"),
            "hit": image[..., index["dd.T"]] > 0}


def integrator_estimates(scene, origins: np.ndarray, directions: np.ndarray, integrator: dict, *, repeats: int,
                         seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error of a Mitsuba integrator's radiance along given rays.

    Each ray is traced ``repeats`` times by ``integrator.sample`` (Mitsuba's own
    estimator, e.g. ``{"type": "direct", "emitter_samples": 1, "bsdf_samples": 1}``)
    with an independent sampler, so the spread of the repeats gives each
    ray's standard error, as the truth's ``*_stderr`` layers give ours.

    Parameters
    ----------
    scene : mitsuba.Scene
    origins, directions : (N, 3) float arrays
        World-space rays (directions unit length).
    integrator : dict
        ``mi.load_dict`` description of a sampling integrator.
    repeats : int
        Independent estimates per ray (2 or more).
    seed : int
        Seed of the sampler (use one that differs from the truth's).

    Returns
    -------
    mean, stderr : (N, 3) float64 arrays
        Linear radiance and its standard error ``std(estimates) / sqrt(repeats)``.
    """
    import drjit as dr
    import mitsuba as mi

    count = origins.shape[0]
    wavefront = count * repeats
    o = np.repeat(np.asarray(origins, dtype=np.float32), repeats, axis=0)  # ray i's repeats are adjacent
    d = np.repeat(np.asarray(directions, dtype=np.float32), repeats, axis=0)
    ray = mi.RayDifferential3f(mi.Point3f(o[:, 0], o[:, 1], o[:, 2]), mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, wavefront)
    estimator = mi.load_dict(integrator)
    spectrum, _, _ = estimator.sample(scene, sampler, ray)
    value = mi.Color3f(spectrum)
    dr.eval(value)
    samples = np.stack([np.asarray(value.x), np.asarray(value.y), np.asarray(value.z)], axis=-1)
    samples = samples.astype(np.float64).reshape(count, repeats, 3)
    return samples.mean(axis=1), samples.std(axis=1, ddof=1) / np.sqrt(repeats)
