"""Rendering: rays, shapes, the `Scene` pytree, camera, images, materials, emitters, estimators.

Conventions: one ray (or one shading point) in, one result out; batch with `jax.vmap`. Vectors
are `(3,)` float arrays and colours linear RGB `(3,)`. Local shading-frame directions have the
normal along +z; `wo` points toward the viewer and `wi` toward the light, both away from the
surface. A scene's kinds (geometry groups, materials, emitters) are static metadata, so the
traced program contains code only for the kinds the scene holds. See docs/render_scenes.md.
"""

# --- Geometry, scene, camera, images (geometry helper) ------------------------------------------
from ._render._camera import Camera as Camera
from ._render._camera import camera_ray as camera_ray
from ._render._camera import look_at as look_at
from ._render._camera import pixel_coordinates as pixel_coordinates
from ._render._geometry import Hit as Hit
from ._render._geometry import Parallelograms as Parallelograms
from ._render._geometry import Spheres as Spheres
from ._render._geometry import Triangles as Triangles
from ._render._geometry import cube as cube
from ._render._geometry import cube_triangles as cube_triangles
from ._render._geometry import offset_origin as offset_origin
from ._render._geometry import ray_epsilon as ray_epsilon
from ._render._geometry import rectangle as rectangle
from ._render._geometry import shadow_epsilon as shadow_epsilon
from ._render._geometry import sphere as sphere
from ._render._geometry import transform_direction as transform_direction
from ._render._geometry import transform_point as transform_point
from ._render._geometry import triangle_mesh as triangle_mesh
from ._render._image import read_pfm as read_pfm
from ._render._image import srgb_encode as srgb_encode
from ._render._image import tonemap as tonemap
from ._render._image import write_estimate_images as write_estimate_images
from ._render._image import write_image as write_image
from ._render._image import write_pfm as write_pfm
from ._render._image import write_png as write_png
from ._render._image_mean import image_mean as image_mean
from ._render._scene import Scene as Scene
from ._render._scene import SceneObject as SceneObject
from ._render._scene import apply_material as apply_material
from ._render._scene import build_scene as build_scene
from ._render._scene import closest_hit as closest_hit
from ._render._scene import emitted_radiance as emitted_radiance
from ._render._scene import incident_radiance as incident_radiance
from ._render._scene import material_eval as material_eval
from ._render._scene import material_pdf as material_pdf
from ._render._scene import material_sample as material_sample
from ._render._scene import occluded as occluded
from ._render._scene import visible as visible
from ._render._scenes import cornell_box as cornell_box
from ._render._scenes import furnace_sphere as furnace_sphere
from ._render._scenes import icosphere as icosphere
from ._render._scenes import soft_shadow_scene as soft_shadow_scene

__all__ = [
    # geometry, scene, camera, images
    "Camera",
    "Hit",
    "Parallelograms",
    "Scene",
    "SceneObject",
    "Spheres",
    "Triangles",
    "apply_material",
    "build_scene",
    "camera_ray",
    "closest_hit",
    "cornell_box",
    "cube",
    "cube_triangles",
    "emitted_radiance",
    "furnace_sphere",
    "icosphere",
    "image_mean",
    "incident_radiance",
    "look_at",
    "material_eval",
    "material_pdf",
    "material_sample",
    "occluded",
    "offset_origin",
    "pixel_coordinates",
    "ray_epsilon",
    "read_pfm",
    "rectangle",
    "shadow_epsilon",
    "soft_shadow_scene",
    "sphere",
    "srgb_encode",
    "tonemap",
    "transform_direction",
    "transform_point",
    "triangle_mesh",
    "visible",
    "write_estimate_images",
    "write_image",
    "write_pfm",
    "write_png",
]

# --- Materials (BRDFs in a local shading frame) ---------------------------------------------------
from ._render._emitters import AreaEmitters as AreaEmitters
from ._render._emitters import DiskLights as DiskLights
from ._render._emitters import EmitterHit as EmitterHit
from ._render._emitters import EmitterSample as EmitterSample

# --- Emitters and irradiance estimators -----------------------------------------------------------
from ._render._emitters import RectangleLights as RectangleLights
from ._render._emitters import SphereLights as SphereLights
from ._render._emitters import TriangleLights as TriangleLights
from ._render._emitters import emitted_radiance_along as emitted_radiance_along
from ._render._emitters import emitter_pdf as emitter_pdf
from ._render._emitters import emitter_radiance as emitter_radiance
from ._render._emitters import incident_radiance_function as incident_radiance_function
from ._render._emitters import intersect_emitters as intersect_emitters
from ._render._emitters import sample_emitter as sample_emitter
from ._render._emitters import selection_distribution as selection_distribution
from ._render._irradiance import METHODS as METHODS
from ._render._irradiance import disk_irradiance_on_axis as disk_irradiance_on_axis
from ._render._irradiance import irradiance_contribution as irradiance_contribution
from ._render._irradiance import irradiance_cosine as irradiance_cosine
from ._render._irradiance import irradiance_light_area as irradiance_light_area
from ._render._irradiance import irradiance_light_solid_angle as irradiance_light_solid_angle
from ._render._irradiance import irradiance_uniform_hemisphere as irradiance_uniform_hemisphere
from ._render._irradiance import polygon_irradiance as polygon_irradiance
from ._render._irradiance import polygon_solid_angle as polygon_solid_angle
from ._render._irradiance import sphere_light_irradiance as sphere_light_irradiance
from ._render._irradiance import sphere_solid_angle as sphere_solid_angle
from ._render._irradiance import uniform_sky_irradiance as uniform_sky_irradiance
from ._render._materials import GGX as GGX
from ._render._materials import AbstractMaterial as AbstractMaterial
from ._render._materials import GGXConductor as GGXConductor
from ._render._materials import Lambertian as Lambertian
from ._render._materials import MaterialSample as MaterialSample
from ._render._materials import Mirror as Mirror
from ._render._materials import Phong as Phong
from ._render._materials import conductor_fresnel as conductor_fresnel
from ._render._materials import directional_albedo as directional_albedo
from ._render._materials import reflect as reflect
from ._render._materials import schlick_fresnel as schlick_fresnel
from ._render._materials import select_material as select_material
from ._render._materials import stack_materials as stack_materials

__all__ += [
    "AbstractMaterial",
    "MaterialSample",
    "Lambertian",
    "Phong",
    "GGX",
    "GGXConductor",
    "Mirror",
    "stack_materials",
    "select_material",
    "directional_albedo",
    "reflect",
    "schlick_fresnel",
    "conductor_fresnel",
    "RectangleLights",
    "TriangleLights",
    "DiskLights",
    "SphereLights",
    "AreaEmitters",
    "EmitterSample",
    "EmitterHit",
    "selection_distribution",
    "sample_emitter",
    "emitter_pdf",
    "emitter_radiance",
    "intersect_emitters",
    "emitted_radiance_along",
    "incident_radiance_function",
    "irradiance_uniform_hemisphere",
    "irradiance_cosine",
    "irradiance_light_area",
    "irradiance_light_solid_angle",
    "irradiance_contribution",
    "uniform_sky_irradiance",
    "sphere_light_irradiance",
    "disk_irradiance_on_axis",
    "polygon_irradiance",
    "polygon_solid_angle",
    "sphere_solid_angle",
    "METHODS",
]

# --- Direct illumination (light / BRDF / MIS) and the direct-lighting renderer --------------------
from ._render._direct import STRATEGIES as STRATEGIES  # noqa: E402
from ._render._direct import direct_dimension as direct_dimension  # noqa: E402
from ._render._direct import direct_illumination as direct_illumination  # noqa: E402
from ._render._direct import render_direct as render_direct  # noqa: E402

__all__ += ["STRATEGIES", "direct_dimension", "direct_illumination", "render_direct"]

# --- Path tracing (fixed maximum depth, Russian roulette) ---------------------------------------
from ._render._path import INTEGRATORS as INTEGRATORS  # noqa: E402
from ._render._path import RUSSIAN_ROULETTE as RUSSIAN_ROULETTE  # noqa: E402
from ._render._path import bounce_dimension as bounce_dimension  # noqa: E402
from ._render._path import padded_stratified as padded_stratified  # noqa: E402
from ._render._path import path_dimension as path_dimension  # noqa: E402
from ._render._path import path_integrand as path_integrand  # noqa: E402
from ._render._path import render_path as render_path  # noqa: E402
from ._render._path import trace_path as trace_path  # noqa: E402

__all__ += [
    "INTEGRATORS",
    "RUSSIAN_ROULETTE",
    "bounce_dimension",
    "padded_stratified",
    "path_dimension",
    "path_integrand",
    "render_path",
    "trace_path",
]
from ._render._distribution import distribution_dimension as distribution_dimension  # noqa: E402
from ._render._distribution import trace_distribution as trace_distribution  # noqa: E402

__all__ += ["distribution_dimension", "trace_distribution"]

# --- Export to Mitsuba 3's scene dictionary ----------------------------------------------------
from ._render._mitsuba import mitsuba_dict as mitsuba_dict  # noqa: E402

__all__ += ["mitsuba_dict"]

# --- Path guiding (learned spatio-directional sampling in the path tracer) ----------------------
from ._render._guide import DEFAULT_SELECTIONS as DEFAULT_SELECTIONS  # noqa: E402
from ._render._guide import Guide as Guide  # noqa: E402
from ._render._guide import GuidedRender as GuidedRender  # noqa: E402
from ._render._guide import GuideSamples as GuideSamples  # noqa: E402
from ._render._guide import SpatialTree as SpatialTree  # noqa: E402
from ._render._guide import build_tree as build_tree  # noqa: E402
from ._render._guide import combine_passes as combine_passes  # noqa: E402
from ._render._guide import default_directional as default_directional  # noqa: E402
from ._render._guide import fit_guide as fit_guide  # noqa: E402
from ._render._guide import initial_guide as initial_guide  # noqa: E402
from ._render._guide import render_guided as render_guided  # noqa: E402
from ._render._guide import vmf_map_step as vmf_map_step  # noqa: E402

__all__ += [
    "DEFAULT_SELECTIONS",
    "Guide",
    "GuideSamples",
    "GuidedRender",
    "SpatialTree",
    "build_tree",
    "combine_passes",
    "default_directional",
    "fit_guide",
    "initial_guide",
    "render_guided",
    "vmf_map_step",
]
