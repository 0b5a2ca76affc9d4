"""What each built-in technique declares: its name, the effects it renders, a one-line
summary and its parameters (types, defaults, bounds), apart from the code that renders it.

``shadowproof techniques`` lists the built-ins from here (:func:`.registry.declared`), so
listing them imports none of the GL code (moderngl, OpenGL) their modules hold, and a run
is planned from the same declarations. Each technique's class takes its own
(``class ShadowMap(Technique, declared=SHADOW_MAP)``), so the two cannot differ. A plugin
declares on its class (:class:`~.technique.Technique`); it is listed by loading it.
"""

from __future__ import annotations

from shadowproof.scenes.effects import Effect

from .technique import Declaration, Param

# Upper bounds of the shadow-map family's parameters, checked when a run is planned (before
# any reference is traced), independent of the GL that will render: the render still
# refuses a map larger than this GL's GL_MAX_TEXTURE_SIZE (a point light's 3x2 atlas needs
# 3 sides).
#: Map texels per side: 16384 is the GL_MAX_TEXTURE_SIZE that OpenGL 4.5 guarantees.
MAX_MAP_RESOLUTION = 16384
#: Texel radii and offsets (search and filter radii, normal offset, slope-bias scale): a
#: whole map side; beyond that a kernel or an offset covers nothing more.
MAX_TEXELS = float(MAX_MAP_RESOLUTION)
#: Odd PCF kernel width: 63 x 63 = 3969 depth compares per pixel, already seconds per frame
#: on llvmpipe; widths in the millions never finish.
MAX_PCF_WIDTH = 63
#: Taps of a sampled kernel (PCSS blocker search and filter), per pixel.
MAX_KERNEL_SAMPLES = 1024
#: Odd box-filter width over a map (VSM blur), texels per pass per texel.
MAX_BLUR_WIDTH = 255
#: Values that reach a shader as float32 uniforms (scene-unit biases, scales, variance
#: floors): the largest finite float32 (``np.finfo(np.float32).max``, written out so that
#: listing the techniques imports no numpy); beyond it the shader sees infinity.
MAX_FLOAT32 = float.fromhex("0x1.fffffep+127")

#: Most cascades: the shader's uniform arrays hold eight (engines ship 2 to 4, rarely 8).
MAX_CASCADES = 8
#: Split schemes of cascaded shadow maps.
SPLIT_SCHEMES = ("uniform", "log", "practical")
#: Largest exponent: beyond it a float32 depth step (about 6e-8 below 1) already changes
#: the visibility by several per cent, and the map is a binary test with noise.
MAX_EXPONENT = 10000.0

# Upper bounds of the light map's parameters.
#: Densest atlas asked for, texels per scene unit: 1024 already gives a unit cube six
#: million texels; the bake's point budget (``lightmap.MAX_BAKE_POINTS``) is the real limit.
MAX_TEXELS_PER_UNIT = 1024.0
#: Widest gap between charts, texels (a whole small atlas).
MAX_PADDING = 64
#: Dilation passes: each fills one more ring of texels; 64 rings cover any padding.
MAX_DILATE = 64
#: Texel samples per side: 16 x 16 = 256 points a texel.
MAX_SUPERSAMPLE = 16
#: Light samples per bake point of an area light (the reference's own cap per pixel).
MAX_AREA_SAMPLES = 4096

#: The lookup parameters the filtered maps share (``vsm``, ``esm``): biases and the camera
#: pass's depth buffer, with the same defaults and bounds.
FILTERED_LOOKUP_PARAMS = (
    Param("depth_bias", float, 0.0, "constant bias, scene units", minimum=0.0, maximum=MAX_FLOAT32),
    Param(
        "slope_bias",
        float,
        0.5,
        "scale of the receiver's depth slope across a texel",
        minimum=0.0,
        maximum=MAX_TEXELS,
    ),
    Param(
        "normal_offset",
        float,
        0.5,
        "lookup offset along the normal, texels",
        minimum=0.0,
        maximum=MAX_TEXELS,
    ),
    Param(
        "camera_depth",
        str,
        "depth24",
        "camera pass depth buffer",
        choices=("depth24", "reversed_z"),
    ),
)

#: :class:`.shadow_map.ShadowMap`
SHADOW_MAP = Declaration(
    name="shadow_map",
    effects=(Effect.HARD_SHADOWS, Effect.SOFT_SHADOWS),
    summary=(
        "Shadow mapping: orthographic map for directional lights, perspective for "
        "spot lights, a cube map (3x2 atlas) for point lights and for area lights "
        "(from their centre)"
    ),
    params=(
        Param(
            "resolution",
            int,
            2048,
            "texels per side (per cube face)",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
        Param(
            "depth_bias", float, 0.0, "constant bias, scene units", minimum=0.0, maximum=MAX_FLOAT32
        ),
        Param(
            "slope_bias",
            float,
            1.5,
            "scale of the receiver's depth slope across a texel",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "normal_offset",
            float,
            0.5,
            "lookup offset along the normal, texels",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "pcf",
            int,
            1,
            "odd PCF kernel width in texels; 1 = none",
            minimum=1,
            odd=True,
            maximum=MAX_PCF_WIDTH,
        ),
        Param(
            "pcf_receiver_plane",
            bool,
            True,
            "PCF taps compare at the receiver's plane "
            "(receiver-plane depth bias): wide kernels do not shadow tilted receivers",
        ),
        Param(
            "depth_format",
            str,
            "depth24",
            "shadow-map depth format",
            choices=("depth24", "depth32f"),
        ),
        Param(
            "cull",
            str,
            "none",
            "faces culled when drawing the map",
            choices=("none", "front", "back"),
        ),
        Param(
            "texel_offset",
            float,
            0.0,
            "texels added to both lookup coordinates: 0 is "
            "right; 0.5 reproduces the half-texel (texel-centre) bug, to test that "
            "scoring calls it misregistration",
            minimum=-MAX_TEXELS,
            maximum=MAX_TEXELS,
            omit_default=True,
        ),
        Param(
            "ambient",
            float,
            0.0,
            "fault injection: visibility becomes ambient + (1 - ambient) * visibility (a "
            "shadowed picture with ambient light: a faint umbra); 0 is right",
            minimum=0.0,
            maximum=1.0,
            omit_default=True,
        ),
        Param(
            "aspect_fault",
            bool,
            False,
            "fault injection: the map is drawn at the window's aspect ratio and looked up "
            "at aspect 1 (straight-edged wrong regions); false is right",
            omit_default=True,
        ),
        Param(
            "light_offset",
            float,
            0.0,
            "fault injection: the map is drawn from the light moved this many scene units "
            "along the map's x axis, looked up from where it is (a light placed wrongly; "
            "shadows displaced); 0 is right",
            minimum=-MAX_FLOAT32,
            maximum=MAX_FLOAT32,
            omit_default=True,
        ),
        Param(
            "camera_depth",
            str,
            "depth24",
            "camera pass depth buffer: 24-bit, or float32 reversed-Z for huge near/far ratios",
            choices=("depth24", "reversed_z"),
        ),
        Param(
            "fit",
            str,
            "scene",
            "directional lights: the map covers the scene (stable "
            "under camera motion) or the camera's view frustum",
            choices=("scene", "view"),
            omit_default=True,
        ),
        Param(
            "stabilize",
            bool,
            False,
            "fit=view: bounding-sphere fit, origin snapped to "
            "whole texels (camera motion does not move texel edges)",
            omit_default=True,
        ),
    ),
)


#: :class:`.pcss.PCSS`
PCSS = Declaration(
    name="pcss",
    effects=(Effect.SOFT_SHADOWS,),
    summary=(
        "Percentage-closer soft shadows: blocker search, penumbra estimate and "
        "variable PCF over a cube map from the area light's centre"
    ),
    params=(
        Param(
            "resolution",
            int,
            1024,
            "texels per cube-face side",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
        Param(
            "light_size",
            float,
            1.0,
            "scale of the light's equivalent disk radius",
            minimum=0.0,
            maximum=MAX_FLOAT32,
        ),
        Param(
            "blocker_samples",
            int,
            32,
            "taps of the blocker search",
            minimum=1,
            maximum=MAX_KERNEL_SAMPLES,
        ),
        Param(
            "filter_samples",
            int,
            48,
            "taps of the variable PCF",
            minimum=1,
            maximum=MAX_KERNEL_SAMPLES,
        ),
        Param(
            "max_search_texels",
            float,
            256.0,
            "cap of the blocker-search radius, texels",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "min_filter_texels",
            float,
            1.0,
            "smallest PCF radius, texels",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "max_filter_texels",
            float,
            192.0,
            "largest PCF radius, texels",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param("rotate", bool, False, "per-pixel kernel rotation (banding becomes noise)"),
        Param(
            "depth_bias", float, 0.0, "constant bias, scene units", minimum=0.0, maximum=MAX_FLOAT32
        ),
        Param(
            "slope_bias",
            float,
            1.5,
            "scale of the receiver's depth slope across a texel",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "depth_format",
            str,
            "depth24",
            "shadow-map depth format",
            choices=("depth24", "depth32f"),
        ),
    ),
)


#: :class:`.shadow_volume.ShadowVolume`
SHADOW_VOLUME = Declaration(
    name="shadow_volume",
    effects=(Effect.HARD_SHADOWS,),
    summary=(
        "Stencil shadow volumes: z-pass or z-fail counting, silhouette or "
        "per-triangle volumes, extruded to infinity, depth-clamped or finite"
    ),
    params=(
        Param(
            "method",
            str,
            "zfail",
            "stencil counting: zpass (from the eye) or zfail "
            "(Carmack's reverse, from infinity; capped volumes)",
            choices=("zpass", "zfail"),
        ),
        Param(
            "silhouette",
            bool,
            True,
            "true: sides on silhouette edges; false: three quads per light-facing triangle",
        ),
        Param(
            "far",
            str,
            "infinite",
            "volume end: infinite (w = 0, infinite far plane), "
            "clamp (depth clamp, finite extrusion past the far plane), finite",
            choices=("infinite", "clamp", "finite"),
        ),
    ),
)


#: :class:`.planar_reflection.PlanarReflection`
PLANAR_REFLECTION = Declaration(
    name="planar_reflection",
    effects=(Effect.PLANAR_REFLECTIONS,),
    summary=(
        "Planar mirrors: the scene mirrored about each mirror's plane, masked by the "
        "stencil (user clip plane) or rendered from the mirrored camera into a texture "
        "projected onto the mirror (oblique near plane); shadows from the shadow map or "
        "from stencil shadow volumes counted in the mirrored view"
    ),
    params=(
        Param(
            "method",
            str,
            "stencil",
            "stencil: mirrored scene masked by the stencil; "
            "texture: mirrored camera rendered to a texture projected onto the mirror",
            choices=("stencil", "texture"),
        ),
        Param(
            "clip",
            bool,
            True,
            "clip away what lies behind the mirror (stencil: user clip "
            "plane; texture: oblique near plane); false shows what that prevents",
        ),
        Param(
            "shadows",
            str,
            "shadow_map",
            "shadows in the scene and its reflection: "
            "shadow_map (the shadow map, sampled by the mirrored passes), shadow_volume "
            "(z-fail stencil shadow volumes, counted in the mirrored view too; method = "
            "texture then clips with a user clip plane), none",
            choices=("shadow_map", "shadow_volume", "none"),
        ),
        Param(
            "shadow_resolution",
            int,
            2048,
            "shadow-map texels per side (shadows = "
            "shadow_map; the shadow_map technique's other defaults)",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
    ),
)


#: :class:`.vsm.VarianceShadowMap`
VSM = Declaration(
    name="vsm",
    effects=(Effect.HARD_SHADOWS, Effect.SOFT_SHADOWS),
    summary=(
        "Variance shadow maps: filtered depth moments and Chebyshev's bound "
        "(orthographic, perspective or cube map, like shadow_map)"
    ),
    params=(
        Param(
            "resolution",
            int,
            1024,
            "texels per side (per cube face)",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
        Param(
            "blur",
            int,
            5,
            "odd box-filter width in texels over the moments",
            minimum=1,
            odd=True,
            maximum=MAX_BLUR_WIDTH,
        ),
        Param(
            "min_variance",
            float,
            0.01,
            "variance floor, in squared texels at the receiver",
            minimum=0.0,
            maximum=MAX_FLOAT32,
        ),
        # maximum 1 refuses larger values at plan time; 1 itself is refused when rendering
        # (the bound is exclusive, Param's inclusive).
        Param(
            "bleed_reduction",
            float,
            0.2,
            "light-bleeding reduction threshold in [0, 1)",
            minimum=0.0,
            maximum=1.0,
        ),
        *FILTERED_LOOKUP_PARAMS,
    ),
)


#: :class:`.esm.ExponentialShadowMap`
ESM = Declaration(
    name="esm",
    effects=(Effect.HARD_SHADOWS,),
    summary=(
        "Exponential shadow maps: filtered exp(c * depth), min(1, E[exp(c d)] exp(-c z)) "
        "(orthographic, perspective or cube map, like shadow_map)"
    ),
    params=(
        Param(
            "resolution",
            int,
            1024,
            "texels per side (per cube face)",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
        Param(
            "exponent",
            float,
            80.0,
            "the constant c of exp(c * (d_occluder - d_receiver)), depths normalised to "
            "[0, 1] between the map's near and far planes: 40-80 is usual; a low c "
            "draws a faint umbra (visibility well above 0 inside the shadow)",
            minimum=0.0,
            maximum=MAX_EXPONENT,
        ),
        Param(
            "blur",
            int,
            5,
            "odd box-filter width in texels over exp(c * depth) (1 = none)",
            minimum=1,
            odd=True,
            maximum=MAX_BLUR_WIDTH,
        ),
        *FILTERED_LOOKUP_PARAMS,
    ),
)


#: :class:`.csm.CascadedShadowMap`
CSM = Declaration(
    name="csm",
    effects=(Effect.HARD_SHADOWS,),
    summary=(
        "Cascaded shadow maps for directional lights: the view split into 1-8 "
        "cascades, each with its own orthographic map (optionally stabilised)"
    ),
    params=(
        Param("cascades", int, 4, "number of cascades", minimum=1, maximum=MAX_CASCADES),
        Param(
            "resolution",
            int,
            1024,
            "texels per side of each cascade's map",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
        Param(
            "split",
            str,
            "practical",
            "split scheme of the view depth range",
            choices=SPLIT_SCHEMES,
        ),
        Param(
            "lambda",
            float,
            0.75,
            "practical split: weight of the log scheme",
            minimum=0.0,
            maximum=1.0,
        ),
        Param(
            "fit",
            str,
            "cascade",
            "each map covers its interval's slice (cascade) or "
            "everything from the near plane to the interval's end (scene)",
            choices=("cascade", "scene"),
        ),
        Param(
            "stabilize",
            bool,
            False,
            "bounding-sphere fit and origin snapped to whole "
            "texels: camera motion does not move texel edges",
        ),
        Param(
            "selection",
            str,
            "interval",
            "how a pixel picks its cascade",
            choices=("interval", "map"),
        ),
        Param(
            "blend",
            float,
            0.0,
            "blend band, share of each cascade's interval faded into the next (0 = hard seams)",
            minimum=0.0,
            maximum=1.0,
        ),
        Param(
            "depth_bias", float, 0.0, "constant bias, scene units", minimum=0.0, maximum=MAX_FLOAT32
        ),
        Param(
            "slope_bias",
            float,
            1.5,
            "scale of the receiver's depth slope across a texel of its cascade",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "normal_offset",
            float,
            0.5,
            "lookup offset along the normal, texels of the cascade",
            minimum=0.0,
            maximum=MAX_TEXELS,
        ),
        Param(
            "pcf",
            int,
            1,
            "odd PCF kernel width in texels; 1 = none",
            minimum=1,
            odd=True,
            maximum=MAX_PCF_WIDTH,
        ),
        Param("pcf_receiver_plane", bool, True, "PCF taps compare at the receiver's plane"),
        Param(
            "depth_format",
            str,
            "depth24",
            "depth format of the cascade maps",
            choices=("depth24", "depth32f"),
        ),
    ),
)


#: :class:`.lightmap.Lightmap`
LIGHTMAP = Declaration(
    name="lightmap",
    effects=(Effect.HARD_SHADOWS, Effect.SOFT_SHADOWS),
    summary=(
        "Light maps: each light's visibility baked per texel of an xatlas atlas "
        "(ray traced or from a shadow map), sampled through UVs per frame"
    ),
    params=(
        Param(
            "texels_per_unit",
            float,
            16.0,
            "atlas texels per scene unit (16: a 20 x 20 ground bakes in well under a second)",
            minimum=0.25,
            maximum=MAX_TEXELS_PER_UNIT,
        ),
        Param(
            "padding",
            int,
            2,
            "empty texels between charts (2: bilinear taps and one "
            "dilated ring stay inside a chart's own texels)",
            minimum=0,
            maximum=MAX_PADDING,
        ),
        Param(
            "dilate",
            int,
            2,
            "passes filling empty texels from filled neighbours (as many as the padding)",
            minimum=0,
            maximum=MAX_DILATE,
        ),
        Param(
            "supersample", int, 2, "bake samples per texel side", minimum=1, maximum=MAX_SUPERSAMPLE
        ),
        Param(
            "bake",
            str,
            "raytrace",
            "visibility per sample: the reference's rays, or a shadow map",
            choices=("raytrace", "shadow_map"),
        ),
        Param("filter", str, "bilinear", "camera-pass lookup", choices=("nearest", "bilinear")),
        Param(
            "area_samples",
            int,
            16,
            "light samples per bake point of an area light (raytrace; one 4x4 stratified block)",
            minimum=1,
            maximum=MAX_AREA_SAMPLES,
        ),
        Param(
            "map_resolution",
            int,
            2048,
            "depth-map texels per side (bake=shadow_map)",
            minimum=16,
            maximum=MAX_MAP_RESOLUTION,
        ),
    ),
)

#: Each built-in declaration by the entry point (``module:Class``) that registers its
#: technique (pyproject.toml's ``shadowproof.techniques`` group): the registry lists these
#: without loading them.
BY_ENTRY_POINT = {
    "shadowproof.raster.shadow_map:ShadowMap": SHADOW_MAP,
    "shadowproof.raster.pcss:PCSS": PCSS,
    "shadowproof.raster.shadow_volume:ShadowVolume": SHADOW_VOLUME,
    "shadowproof.raster.planar_reflection:PlanarReflection": PLANAR_REFLECTION,
    "shadowproof.raster.vsm:VarianceShadowMap": VSM,
    "shadowproof.raster.esm:ExponentialShadowMap": ESM,
    "shadowproof.raster.csm:CascadedShadowMap": CSM,
    "shadowproof.raster.lightmap:Lightmap": LIGHTMAP,
}
