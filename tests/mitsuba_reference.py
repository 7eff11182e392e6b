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
