"""The reference's light transport: what the rasterizer's techniques model, exactly.

Every technique penumbra measures draws direct illumination (point, spot, directional
and area lights, the environment as image-based light) on diffuse and Blinn-Phong
surfaces, seen directly or through chains of perfect mirrors. None of them draws
diffuse interreflection. Mitsuba's `path` integrator with a path depth deep enough for
a mirror recursion also adds that many diffuse bounces: on `two_mirrors` the reference
lit the balls' dark sides by the floor's bounce light, so every record there measured
the missing global illumination, and deeper recursion (deeper paths) looked worse.

`radiance` is the estimator of the transport the techniques model: a camera path
follows delta (mirror) reflections for as long as `max_depth` allows and ends at the
first non-delta surface with direct illumination — emitter sampling and BSDF sampling
combined by the power heuristic, exactly as Mitsuba's `path` integrator does at its
first vertex (src/integrators/path.cpp: `mis_weight`, `sample_emitter_direction`,
`pdf_emitter_direction`) — plus the emission it sees on the way (visible emitters,
the environment). With no mirrors it is `path` at max_depth 2, the direct-light
reference the other scenes always had. The depth is counted as `path` counts it, so a
chain of k mirrors needs max_depth k + 2 for direct light at its end.
"""
from __future__ import annotations

import numpy as np

#: Wavefront size (paths traced at once): bounds memory. At 2²¹ and 2²⁰ lanes a worker
#: peaked at 620 MB on two_mirrors' reference (256², mirror depth 4), at 2¹⁹ at 460 MB
#: in the same time. It decides which random numbers each sample gets, so references
#: are cached by it (reference.CENTRE).
MAX_LANES = 1 << 19


def _mis(pdf_a, pdf_b):
    """The power heuristic pdf_a² / (pdf_a² + pdf_b²) (0 where not finite)."""
    import drjit as dr

    a2 = pdf_a * pdf_a
    w = a2 / (a2 + pdf_b * pdf_b)
    return dr.select(dr.isfinite(w), w, 0.0)


def radiance(mi, mi_scene, sampler, ray, max_depth: int):
    """Spectrum per lane: the radiance along `ray` by delta chains ending in direct
    illumination (module docstring). JIT variants; one wavefront, evaluated per vertex."""
    import drjit as dr

    ctx = mi.BSDFContext()
    result = mi.Spectrum(0.0)
    throughput = mi.Spectrum(1.0)
    active = mi.Bool(True)
    prev_si = dr.zeros(mi.SurfaceInteraction3f)
    prev_pdf = mi.Float(1.0)
    prev_delta = mi.Bool(True)  # the camera: its ray is not sampled from a density
    for depth in range(max_depth):
        si = mi_scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=depth == 0, active=active)
        # Emission seen here (MIS against emitter sampling when the last vertex was smooth).
        ds = mi.DirectionSample3f(mi_scene, si=si, ref=prev_si)
        em_pdf = dr.select(prev_delta, 0.0, mi_scene.pdf_emitter_direction(prev_si, ds, active & ~prev_delta))
        result += dr.select(active, throughput * _mis(prev_pdf, em_pdf) * ds.emitter.eval(si, active), 0.0)
        # A smooth vertex ends the chain: only the emission its BSDF sample hits is left.
        active &= si.is_valid() & prev_delta & (depth + 1 < max_depth)
        bsdf = si.bsdf(ray)
        # Emitter sampling at a smooth vertex.
        smooth = active & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        ds, em_weight = mi_scene.sample_emitter_direction(si, sampler.next_2d(smooth), True, smooth)
        smooth &= ds.pdf != 0.0
        wo = si.to_local(ds.d)
        value = bsdf.eval(ctx, si, wo, smooth)
        pdf = bsdf.pdf(ctx, si, wo, smooth)
        weight = dr.select(ds.delta, 1.0, _mis(ds.pdf, pdf))
        result += dr.select(smooth, throughput * weight * value * em_weight, 0.0)
        # BSDF sampling: a delta lane goes on reflecting; a smooth one takes one last step.
        bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
        ray = si.spawn_ray(si.to_world(bs.wo))
        throughput = dr.select(active, throughput * bsdf_weight, 0.0)
        active &= dr.any(throughput != 0.0)
        prev_si, prev_pdf = si, bs.pdf
        prev_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
        dr.eval(result, throughput, ray, active, prev_si, prev_pdf, prev_delta, sampler)
    return result


def centre_render(mi, mi_scene, directions: np.ndarray, origin, spp: int, seed: int, max_depth: int,
                  estimator=None) -> np.ndarray:
    """(K, 3) float32: the mean of `spp` estimates of `radiance` along each of the K rays
    origin + t·directions (K, 3) (the camera rays through the pixel centres).
    estimator(mi, mi_scene, sampler, ray, max_depth) → Spectrum replaces `radiance`
    (tests: Mitsuba's own integrator through the same rays)."""
    estimator = estimator or radiance
    import drjit as dr

    k = len(directions)
    dirs = np.ascontiguousarray(directions, np.float32)
    per_pass = max(1, min(spp, MAX_LANES // max(k, 1)))
    total = np.zeros((k, 3), np.float64)
    done = 0
    for chunk in range(-(-spp // per_pass)):
        n = min(per_pass, spp - done)
        lanes = k * n
        pixel = dr.arange(mi.UInt32, lanes) // n
        direction = dr.gather(mi.Vector3f, mi.Vector3f(dirs[:, 0], dirs[:, 1], dirs[:, 2]), pixel)
        ray = mi.Ray3f(mi.Point3f(*map(float, origin)), direction)
        sampler = mi.load_dict({"type": "independent"})
        # one seed stream per (seed, chunk), folded into 32 bits (the sampler's seed is
        # a UInt32); opaque, so every chunk reuses the compiled kernels
        sampler.seed(dr.opaque(mi.UInt32, (seed * 65521 + chunk) % (1 << 32)), lanes)
        value = dr.block_sum(estimator(mi, mi_scene, sampler, ray, max_depth), n)
        dr.eval(value)
        total += np.stack([np.asarray(value[c], np.float64) for c in range(3)], axis=-1)
        done += n
    return (total / spp).astype(np.float32)
