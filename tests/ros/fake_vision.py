"""A stand-in for snpd.vision in the localizer tests: the 'image' encodes nothing; the pose of
each robot is derived from the mean pixel value, and a mean of 255 makes locate return NaN."""

import math


def make_locate(scenario, robots, vision=None, base_dir=None):
    def locate(image, intrinsics, stamp=None):
        m = float(image.mean())
        if m >= 255:
            return {robots[0]: (math.nan, 0.0, 0.0)}
        return {r: (m / 100.0, 0.1 * i, 0.0) for i, r in enumerate(robots)}

    return locate
