"""The Blender side of synthgen: the only code that imports ``bpy``.

It runs as its own process, either ``python worker.py ...`` with the bpy wheel or
``blender -b --python-exit-code 1 -P worker.py -- ...`` with a standalone Blender (5.0 or
Debian's 3.4), so it needs nothing but what Blender bundles: bpy, mathutils and the standard
library. It receives plain numbers (no synthgen objects) as JSON lines on one pipe and answers
on another; Blender's own output stays on stdout/stderr, which the host sends to a log file.

Requests: {"op": "setup", ...scene..., "camera_shader": OSL source or null, "normal_aov": AOV name or null,
optional "custom_camera": true (frames bring camera shaders of their own: a rolling shutter), optional
"cameras": a rig's other cameras, each {"name", "width", "height", and a lens as the setup's}},
then {"op": "render", "matrix_world", "y_stretch", "sun", "path", optional "lens" (a camera of its own: the
setup's lens_mm, sensor_width_mm, shift_x, shift_y, camera_shader), optional "camera" (a rig camera's name:
rendered through it, at its resolution)}, then {"op": "quit"}; or
{"op": "export_triangles", "mesh", "out"} (the host's triangles of a file only Blender reads), or
{"op": "export_polygons", "mesh", "local_from_file", "out"} (each polygon's triangles and material, in the
order the setup's optional "face_aov" numbers them: the polygon's id, 1-based, written to that value AOV).
Every request gets one answer: {"ok": true, ...} or {"ok": false, "error"}.
The setup answer's "warnings" lists what the user should hear about (textures that would not load).
"""

import array
import json
import math
import os
import re
import shutil
import signal
import struct
import sys
import tempfile
import traceback
import warnings

import bpy
import mathutils

V5 = bpy.app.version >= (4, 2, 0)


def _reset_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


GREY = (0.5, 0.5, 0.5, 1.0)  # what a missing texture or material shows (Blender would show pink)


def _append_blend(path):
    """Append a .blend's renderable mesh objects (and the empties they hang from) to the scene."""
    with bpy.data.libraries.load(path, link=False) as (src, dst):
        dst.objects = list(src.objects)
    for obj in dst.objects:
        if obj is not None and obj.type in ("MESH", "EMPTY") and not obj.hide_render:
            bpy.context.scene.collection.objects.link(obj)


def _import_file(path):
    """Import with the format's importer; returns (every new object, the new mesh objects)."""
    before = set(bpy.data.objects)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
    elif ext == ".ply":
        if hasattr(bpy.ops.wm, "ply_import"):
            bpy.ops.wm.ply_import(filepath=path, forward_axis="Y", up_axis="Z")
        else:
            bpy.ops.import_mesh.ply(filepath=path)
    elif ext in (".glb", ".gltf"):
        bpy.ops.import_scene.gltf(filepath=path)  # converts glTF's Y-up to Z-up itself
    elif ext == ".fbx":
        bpy.ops.import_scene.fbx(filepath=path)
    elif ext == ".blend":
        _append_blend(path)
    else:
        raise ValueError("unsupported mesh format: " + ext)
    new = [o for o in bpy.data.objects if o not in before and o.name in bpy.context.scene.objects]
    meshes = [o for o in new if o.type == "MESH"]
    if not meshes:
        raise ValueError("no mesh objects imported from " + path)
    return new, meshes


def _ply_texture_files(path):
    """``comment TextureFile NAME`` lines of a PLY header, as paths next to the file."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    names = []
    for line in head[: head.find(b"end_header")].decode("ascii", "replace").splitlines():
        t = line.split(None, 2)
        if len(t) == 3 and t[0] == "comment" and t[1].lower() == "texturefile":
            names.append(os.path.join(os.path.dirname(path), t[2].strip()))
    return names


def _add_ply_texture(meshes, path, notes):
    """PLY importers ignore TextureFile: give UV-mapped meshes a material showing that image."""
    files = _ply_texture_files(path)
    if not files:
        return
    try:
        image = bpy.data.images.load(files[0], check_existing=True)
    except RuntimeError:
        notes.append("texture %r could not be loaded; shown neutral grey" % files[0])
        return
    material = bpy.data.materials.new("synthgen_ply_texture")
    material.use_nodes = True
    nt = material.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    for obj in meshes:
        if obj.data.uv_layers and not obj.data.materials:
            obj.data.materials.append(material)


def _import_mesh(path, local_from_file, notes):
    """Import the mesh file and move it into the local frame; returns its mesh objects."""
    new, meshes = _import_file(path)
    M = mathutils.Matrix(local_from_file)
    for obj in new:
        if obj.parent is None or obj.parent not in new:  # children follow their parents
            obj.matrix_world = M @ obj.matrix_world
    if path.lower().endswith(".ply"):
        _add_ply_texture(meshes, path, notes)
    bpy.context.view_layer.update()
    return meshes


def _upstream_image(socket, seen=None):
    """The image texture node feeding ``socket``, through any number of mix/multiply nodes."""
    seen = seen if seen is not None else set()
    for link in socket.links:
        node = link.from_node
        if node.name in seen:
            continue
        seen.add(node.name)
        if node.type == "TEX_IMAGE":
            return node
        for inp in node.inputs:
            found = _upstream_image(inp, seen)
            if found is not None:
                return found
    return None


def _principled(material):
    return next((n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)


def _texture_source(material):
    """The image node that gives the material its colour: the one feeding Base Color, else any."""
    if not material.use_nodes:
        return None
    bsdf = _principled(material)
    if bsdf is not None:
        found = _upstream_image(bsdf.inputs["Base Color"])
        if found is not None:
            return found
    return next((n for n in material.node_tree.nodes if n.type == "TEX_IMAGE"), None)


def _loaded(image):
    return image is not None and image.size[0] > 0  # a missing or undecodable file has size 0


def _relocate(image, folder):
    """Exports made elsewhere name textures by paths of that machine: try the bare name in ``folder``."""
    if image is None or image.packed_file is not None:
        return
    candidate = os.path.join(folder, os.path.basename(image.filepath.replace("\\", "/")))
    if os.path.isfile(candidate):
        image.filepath = candidate
        image.reload()


def _colour_of(material, folder, notes):
    """(image node or None, base colour) with a texture Blender could not load replaced by grey."""
    material.use_nodes = True
    tex = _texture_source(material)
    bsdf = _principled(material)
    base = tuple(bsdf.inputs["Base Color"].default_value) if bsdf is not None else GREY
    if tex is not None and not _loaded(tex.image):
        _relocate(tex.image, folder)
    if tex is not None and not _loaded(tex.image):
        name = bpy.path.abspath(tex.image.filepath) if tex.image is not None else "(none)"
        notes.append("material %r: texture %r could not be loaded; shown neutral grey" % (material.name, name))
        material.node_tree.nodes.remove(tex)
        tex, base = None, GREY
    return tex, base


def _make_baked(material, vertex_colors, folder, notes):
    """Texture as emission: the rendered pixel is the texture's (already lit) colour."""
    tex, base = _colour_of(material, folder, notes)
    nt = material.node_tree
    keep = tex.name if tex is not None else None
    for node in list(nt.nodes):
        if node.name != keep:
            nt.nodes.remove(node)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    if tex is not None:
        tex.interpolation = "Linear"
        nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    elif vertex_colors:
        attr = nt.nodes.new("ShaderNodeVertexColor")
        attr.layer_name = vertex_colors
        nt.links.new(attr.outputs["Color"], emit.inputs["Color"])
    else:
        emit.inputs["Color"].default_value = base
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    # The camera sees the emission directly; as a light it would light nothing (zero bounces), yet
    # Cycles would build a light tree over every triangle: 2.7 GB and 10 s more at 5 M triangles.
    if hasattr(material.cycles, "emission_sampling"):
        material.cycles.emission_sampling = "NONE"
    else:  # Blender < 3.5
        material.cycles.sample_as_light = False


def _make_lit(material, vertex_colors, folder, notes):
    """Keep the importer's Principled BSDF; feed vertex colours in where there is no texture."""
    tex, base = _colour_of(material, folder, notes)
    bsdf = _principled(material)
    if bsdf is None or tex is not None:
        return
    colour = bsdf.inputs["Base Color"]
    for link in list(colour.links):
        material.node_tree.links.remove(link)
    colour.default_value = base
    if vertex_colors:
        attr = material.node_tree.nodes.new("ShaderNodeVertexColor")
        attr.layer_name = vertex_colors
        material.node_tree.links.new(attr.outputs["Color"], colour)


def _vertex_colors(mesh):
    """Name of the mesh's colour attribute (PLY: 'Col'), or '' when it has none."""
    attrs = getattr(mesh, "color_attributes", None)
    if not attrs:
        return ""
    index = getattr(attrs, "render_color_index", 0)
    return attrs[index if 0 <= index < len(attrs) else 0].name


def _setup_materials(objects, shading, folder):
    """Turn every material into what the shading mode needs; returns warnings for the user.

    ``folder`` (the mesh file's) is where a texture Blender cannot find is looked for by name."""
    make = _make_baked if shading == "baked" else _make_lit
    done = set()
    notes = []
    for obj in objects:
        mesh = obj.data
        if not mesh.materials:
            default = bpy.data.materials.new("synthgen_default")
            default.use_nodes = True
            mesh.materials.append(default)
        for mat in mesh.materials:
            if mat is not None and mat.name not in done:
                make(mat, _vertex_colors(mesh), folder, notes)
                done.add(mat.name)
    return notes


def _add_aov(scene, objects, name, kind, source):
    """A ``kind`` ("COLOR" or "VALUE") AOV called ``name``, written by every material from the output socket that
    ``source(nodes)`` adds to its node tree (each material once, however many objects share it)."""
    aov = scene.view_layers[0].aovs.add()
    aov.name, aov.type = name, kind
    done = set()
    for obj in objects:
        for mat in obj.data.materials:
            if mat is None or mat.name in done:
                continue
            done.add(mat.name)
            nodes = mat.node_tree.nodes
            socket, out = source(nodes), nodes.new("ShaderNodeOutputAOV")
            if hasattr(out, "aov_name"):
                out.aov_name = name
            else:  # Blender 3.4: the AOV's name shadows the node's
                out.name = name
            mat.node_tree.links.new(socket, out.inputs["Color" if kind == "COLOR" else "Value"])


def _add_normal_aov(scene, objects, name):
    """Write every surface's geometric normal (world space) to a colour AOV called ``name``.

    Not Cycles' Normal pass: that is the shading normal, interpolated across faces wherever the export
    is smooth-shaded (OBJ ``vn`` and ``s 1``), measured 5 deg off the faces on a coarse terrain and up
    to 58 deg where the export's winding is inconsistent. The AOV leaves the shading as it is."""
    _add_aov(scene, objects, name, "COLOR", lambda nodes: nodes.new("ShaderNodeNewGeometry").outputs["True Normal"])


def _single_user(objects):
    """Objects that share a mesh each get their own copy (a polygon's id is per object)."""
    users = {}
    for obj in objects:
        users[obj.data.name] = users.get(obj.data.name, 0) + 1
    for obj in objects:
        if users[obj.data.name] > 1:
            obj.data = obj.data.copy()


def _add_face_aov(scene, objects, name):
    """Write each polygon's id (1-based, over the objects in import order; exact in float32 below 2^24) to a
    value AOV called ``name``: a face attribute read by every material, so that the host can tell which polygon
    each pixel's first hit is on, from the same camera ray as the depth."""
    _single_user(objects)
    base = 0
    for obj in objects:
        mesh = obj.data
        attribute = mesh.attributes.new(name, "FLOAT", "FACE")
        attribute.data.foreach_set("value", array.array("f", range(base + 1, base + len(mesh.polygons) + 1)))
        base += len(mesh.polygons)

    def face_id(nodes):
        node = nodes.new("ShaderNodeAttribute")
        node.attribute_type, node.attribute_name = "GEOMETRY", name
        return node.outputs["Fac"]

    _add_aov(scene, objects, name, "VALUE", face_id)


def export_polygons(req):
    """Import a file as the setup does and write, for the face AOV's polygons in their order, each polygon's
    triangles (the local frame), the polygon each triangle is of, and each polygon's material (an index into
    the answer's "materials", the names as imported; -1: none)."""
    _reset_scene()
    objects = _import_mesh(req["mesh"], req["local_from_file"], [])
    _single_user(objects)
    vertices, triangles = array.array("f"), array.array("i")
    polygon_of, material_of = array.array("i"), array.array("i")
    names = {}
    base = 0
    for obj in objects:
        mesh = obj.data.copy()
        mesh.transform(obj.matrix_world)
        mesh.calc_loop_triangles()
        co = array.array("f", [0.0]) * (3 * len(mesh.vertices))
        mesh.vertices.foreach_get("co", co)
        tri = array.array("i", [0]) * (3 * len(mesh.loop_triangles))
        mesh.loop_triangles.foreach_get("vertices", tri)
        poly = array.array("i", [0]) * len(mesh.loop_triangles)
        mesh.loop_triangles.foreach_get("polygon_index", poly)
        mat = array.array("i", [0]) * len(mesh.polygons)
        mesh.polygons.foreach_get("material_index", mat)
        own = [names.setdefault(m.name, len(names)) if m is not None else -1 for m in mesh.materials]
        first = len(vertices) // 3
        triangles.extend(tri if first == 0 else array.array("i", (i + first for i in tri)))
        vertices.extend(co)
        polygon_of.extend(poly if base == 0 else array.array("i", (p + base for p in poly)))
        material_of.extend(array.array("i", (own[m] if 0 <= m < len(own) else -1 for m in mat)))
        base += len(mesh.polygons)
        bpy.data.meshes.remove(mesh)
    out = {k: os.path.join(req["out"], k + ".npy") for k in ("vertices", "faces", "polygon", "material")}
    _write_npy(out["vertices"], vertices, "f4", 3)
    _write_npy(out["faces"], triangles, "i4", 3)
    _write_npy(out["polygon"], polygon_of, "i4", 1)
    _write_npy(out["material"], material_of, "i4", 1)
    return {**out, "polygons": base, "materials": sorted(names, key=names.get)}


def _write_npy(path, values, dtype, columns):
    """A .npy file from an ``array.array`` (the worker has no numpy guarantee)."""
    header = "{'descr': '%s%s', 'fortran_order': False, 'shape': (%d, %d), }" % (
        "<" if sys.byteorder == "little" else ">",
        dtype,
        len(values) // columns,
        columns,
    )
    header += " " * (-(11 + len(header)) % 64) + "\n"
    with open(path, "wb") as f:
        f.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode("latin1"))
        values.tofile(f)


def export_triangles(req):
    """Import a file as for rendering and write its evaluated triangles (Blender's world) as .npy."""
    _reset_scene()
    meshes = _import_mesh(req["mesh"], [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)], [])
    depsgraph = bpy.context.evaluated_depsgraph_get()
    vertices, triangles = array.array("f"), array.array("i")
    for obj in meshes:
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        mesh.transform(evaluated.matrix_world)
        mesh.calc_loop_triangles()
        co = array.array("f", [0.0]) * (3 * len(mesh.vertices))
        mesh.vertices.foreach_get("co", co)
        tri = array.array("i", [0]) * (3 * len(mesh.loop_triangles))
        mesh.loop_triangles.foreach_get("vertices", tri)
        base = len(vertices) // 3
        triangles.extend(tri if base == 0 else array.array("i", (i + base for i in tri)))
        vertices.extend(co)
        evaluated.to_mesh_clear()
    out = {"vertices": os.path.join(req["out"], "vertices.npy"), "faces": os.path.join(req["out"], "faces.npy")}
    _write_npy(out["vertices"], vertices, "f4", 3)
    _write_npy(out["faces"], triangles, "i4", 3)
    return out


def _setup_device(scene, device):
    """Pick Cycles' device; 'auto' takes a GPU when one exists. Returns the device used."""
    scene.cycles.device = "CPU"
    if device == "cpu":
        return "CPU"
    prefs = bpy.context.preferences.addons["cycles"].preferences
    wanted = (device.upper(),) if device in ("optix", "cuda") else ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL")
    for backend in wanted:
        try:
            prefs.compute_device_type = backend
        except TypeError:
            continue
        prefs.get_devices()
        gpus = [d for d in prefs.devices if d.type == backend]
        if gpus:
            for d in prefs.devices:
                d.use = d.type == backend
            scene.cycles.device = "GPU"
            return backend
    if device != "auto":
        raise RuntimeError("--device %s: Cycles finds no GPU (%s)" % (device, ", ".join(wanted)))
    return "CPU"


def _build_template():
    """The fixed part of every synthgen scene: Cycles, colour management, output, world, camera, sun.

    ``blend_scenes/build_template.py`` saves exactly this as ``synthgen_template.blend``; a Blender
    that cannot read that file (older than the one that saved it, e.g. Debian's 3.4) builds it here.
    """
    scene = _reset_scene()
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.use_animated_seed = False
    # A pixel's samples all go through its centre, so depth is exact at the OpenCV pixel centre
    # and RGB is the surface seen there, with no blur across depth edges.
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 0.01
    r = scene.render
    r.resolution_percentage = 100
    r.use_persistent_data = True
    r.film_transparent = False
    r.use_compositing = False
    r.use_sequencer = False
    r.use_file_extension = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    im = r.image_settings
    if V5:
        im.media_type = "MULTI_LAYER_IMAGE"
    else:
        im.file_format = "OPEN_EXR_MULTILAYER"
    im.color_depth = "32"
    im.exr_codec = "NONE"
    scene.view_layers[0].use_pass_combined = True
    scene.view_layers[0].use_pass_z = True
    world = bpy.data.worlds.new("synthgen_world")
    world.use_nodes = True
    world.node_tree.nodes.get("Background").inputs["Color"].default_value = (0.6, 0.7, 0.85, 1.0)
    scene.world = world
    cam_data = bpy.data.cameras.new("synthgen_camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.clip_start = 0.01
    cam_data.clip_end = 1e6
    cam = bpy.data.objects.new("synthgen_camera", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    sun_data = bpy.data.lights.new("synthgen_sun", type="SUN")
    sun_data.energy = 3.0
    sun_data.angle = math.radians(0.5)
    sun = bpy.data.objects.new("synthgen_sun", sun_data)
    scene.collection.objects.link(sun)
    return scene


def _blend_version(path):
    """The Blender version (e.g. 500) that saved a .blend, from its header; None if unreadable."""
    try:
        with open(path, "rb") as f:
            head = f.read(32)
    except OSError:
        return None
    m = re.match(rb"BLENDER(?:\d\d-\d\d|[-_])[vV](\d{3,4})", head)  # 5.0: BLENDER17-01v0500; before: BLENDER-v304
    return int(m.group(1)) if m else None


def _start_scene(template):
    """Open the template when this Blender can read it, else build the same scene in code."""
    major, minor = bpy.app.version[:2]
    saved = _blend_version(template) if template else None
    if saved is None or saved > major * 100 + minor:
        return _build_template(), False
    bpy.ops.wm.open_mainfile(filepath=template, load_ui=False)
    return bpy.context.scene, True


def _setup_job(scene, req):
    """The settings that vary per job: sampling, resolution, light, lens."""
    cy = scene.cycles
    cy.samples = req["samples"]
    cy.seed = req["seed"]
    if req["shading"] == "baked":
        cy.max_bounces = 0
    scene.render.resolution_x, scene.render.resolution_y = req["width"], req["height"]
    bg = scene.world.node_tree.nodes.get("Background")
    bg.inputs["Strength"].default_value = 0.0 if req["shading"] == "baked" else 0.3
    sun = scene.objects["synthgen_sun"]
    if req["shading"] == "baked":
        bpy.data.objects.remove(sun)
        return None
    return sun


def _set_lens(camera, lens):
    """Blender's camera for the host's intrinsics: its own perspective camera for a pinhole, a custom
    OSL camera for a distorted lens; returns the folder of the OSL file (None for a pinhole)."""
    camera.sensor_width = lens["sensor_width_mm"]
    camera.lens = lens["lens_mm"]
    camera.shift_x, camera.shift_y = lens["shift_x"], lens["shift_y"]
    if lens.get("camera_shader"):
        return _custom_lens(camera, lens["camera_shader"])
    camera.type = "PERSP"
    return None


def _custom_lens(camera, source):
    """Render through the host's lens model: a custom OSL camera from ``source``; returns the folder
    holding the shader. A Blender without custom cameras (before 4.5, e.g. Debian's 3.4) refuses."""
    if "CUSTOM" not in camera.bl_rna.properties["type"].enum_items.keys():
        raise RuntimeError(
            "Blender %s has no custom (OSL) cameras, which a distorted lens needs (Blender 4.5 or "
            "later; the bpy wheel has them): render it without --blender" % bpy.app.version_string
        )
    folder = tempfile.mkdtemp(prefix="synthgen-lens-")
    path = os.path.join(folder, "synthgen_lens.osl")
    with open(path, "w") as f:
        f.write(source)
    camera.type = "CUSTOM"
    camera.shift_x = camera.shift_y = 0.0  # Cycles shifts the shader's raster position by them
    camera.custom_mode = "EXTERNAL"  # Cycles compiles the file itself; the wheel lacks oslquery for text blocks
    camera.custom_filepath = path
    return folder


def _warp_rig(scene, meshes):
    """Hang the terrain from two empties, ``stretch`` -> ``unframe`` -> meshes, that are identity now.

    fx != fy is rendered by stretching the scene along the camera's y axis (see the host's
    ``camera.y_stretch``): world = C S C^-1 world, C the camera pose, S the stretch. That is a shear
    in the meshes' own axes, which an object's loc/rot/scale cannot hold, but a parent chain can:
    ``stretch`` carries C S (a rotation and an axis-aligned scale), ``unframe`` C^-1 (rigid).
    """
    stretch = bpy.data.objects.new("synthgen_stretch", None)
    unframe = bpy.data.objects.new("synthgen_unframe", None)
    scene.collection.objects.link(stretch)
    scene.collection.objects.link(unframe)
    unframe.parent = stretch
    tops = set()
    for obj in meshes:  # reparent each imported hierarchy at its root, keeping where it is
        while obj.parent is not None:
            obj = obj.parent
        tops.add(obj)
    for top in tops:
        world = top.matrix_world.copy()
        top.parent = unframe
        top.matrix_parent_inverse = mathutils.Matrix.Identity(4)
        top.matrix_basis = world
    return stretch, unframe


def _set_warp(rig, warp):
    stretch, unframe = rig
    if warp is None:
        stretch.matrix_basis = mathutils.Matrix.Identity(4)
        unframe.matrix_basis = mathutils.Matrix.Identity(4)
        return
    camera = mathutils.Matrix(warp["camera"])
    scale = mathutils.Matrix.Diagonal((1.0, warp["factor"], 1.0, 1.0))
    stretch.matrix_basis = camera @ scale
    unframe.matrix_basis = camera.inverted()


LENS_FOLDERS_KEPT = 2  # shader files kept: the camera's and the one before (older ones are never used again)


class Session:
    def __init__(self):
        self.scene = None
        self.camera = None
        self.sun = None
        self.warp = None
        self.stretch = None  # the y stretch the rig holds now (none: identity)
        self.lens_folders = []  # one per lens rendered: a new file is what makes Cycles compile it again
        self.rig = {}  # a rig's other cameras by name: (camera object, width, height), their lenses set once
        self.rig_folders = []  # their shaders' folders, kept for the session
        self.size = None  # the job camera's resolution

    def setup(self, req):
        scene, from_template = _start_scene(req.get("template"))
        notes = []
        objects = _import_mesh(req["mesh"], req["local_from_file"], notes)
        notes += _setup_materials(objects, req["shading"], os.path.dirname(req["mesh"]))
        if req.get("normal_aov"):
            _add_normal_aov(scene, objects, req["normal_aov"])
        if req.get("face_aov"):
            _add_face_aov(scene, objects, req["face_aov"])
        self.sun = _setup_job(scene, req)
        self.camera = scene.camera
        self._lens(req)
        self.scene = scene
        self.size = (req["width"], req["height"])
        for cam in req.get("cameras", ()):  # a rig: a camera object each, switched to per render
            data = self.camera.data.copy()
            obj = bpy.data.objects.new(cam["name"], data)
            scene.collection.objects.link(obj)
            folder = _set_lens(data, cam)
            if folder:
                self.rig_folders.append(folder)
            self.rig[cam["name"]] = (obj, cam["width"], cam["height"])
        self.warp = _warp_rig(scene, objects)
        used = _setup_device(scene, req["device"])
        custom = self.lens_folders or self.rig_folders or req.get("custom_camera")  # a rolling shutter's: one each
        if custom and used not in ("CPU", "OPTIX"):  # Cycles runs OSL cameras on these only
            if req["device"] != "auto":
                raise RuntimeError(
                    "--device %s found %s, but Cycles renders custom (OSL) cameras, which a "
                    "distorted lens needs, only on the CPU or OptiX" % (req["device"], used)
                )
            scene.cycles.device, used = "CPU", "CPU"
            notes.append("Cycles renders the lens's custom camera on the CPU or OptiX only: rendering on the CPU")
        return {
            "blender": bpy.app.version_string,
            "device": used,
            "template": from_template,
            "triangles": sum(len(o.data.polygons) for o in objects),
            "warnings": notes,
        }

    def _lens(self, lens):
        folder = _set_lens(self.camera.data, lens)
        if folder:
            self.lens_folders.append(folder)
        while len(self.lens_folders) > LENS_FOLDERS_KEPT:  # a rolling shutter writes one per frame
            shutil.rmtree(self.lens_folders.pop(0), ignore_errors=True)

    def render(self, req):
        if req.get("lens"):  # a shot of another camera (a flight's shots may each have their own)
            self._lens(req["lens"])
        camera, width, height = self.rig[req["camera"]] if req.get("camera") else (self.camera, *self.size)
        if self.scene.camera != camera:  # a rig renders each frame through its cameras in turn
            self.scene.camera = camera
            self.scene.render.resolution_x, self.scene.render.resolution_y = width, height
        camera.matrix_world = mathutils.Matrix(req["matrix_world"])
        stretch = req.get("y_stretch")
        if stretch != self.stretch:  # touching the rig, even with the same matrix, re-syncs all geometry
            _set_warp(self.warp, stretch)
            self.stretch = stretch
        if self.sun is not None:
            to_sun = mathutils.Vector(req["sun"])
            self.sun.rotation_euler = to_sun.to_track_quat("Z", "Y").to_euler()
        self.scene.render.filepath = req["path"]
        bpy.ops.render.render(write_still=True)
        if not os.path.exists(req["path"]):
            raise RuntimeError("Blender wrote no image to " + req["path"])
        if req.get("faces_path"):
            # Several samples a pixel average the face AOV over the polygons they see, while the depth is the
            # first sample's (the pixel centre's): one sample again gives that sample's polygon.
            samples = self.scene.cycles.samples
            self.scene.cycles.samples = 1
            self.scene.render.filepath = req["faces_path"]
            try:
                bpy.ops.render.render(write_still=True)
            finally:
                self.scene.cycles.samples = samples
        return {"path": req["path"]}

    def close(self):
        for folder in self.lens_folders + self.rig_folders:
            shutil.rmtree(folder, ignore_errors=True)


def _args():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    return int(argv[0]), int(argv[1])


def main():
    warnings.simplefilter("ignore", DeprecationWarning)  # 5.0 deprecates use_nodes; 3.4 needs it
    # A terminal's Ctrl-C reaches the whole process group: the host handles it and closes this
    # session in order. The host starts us with SIGINT ignored; a Blender binary installs its own
    # handler at start-up, which this replaces.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    req_fd, resp_fd = _args()
    requests = os.fdopen(req_fd, "r", encoding="utf-8")
    responses = os.fdopen(resp_fd, "w", encoding="utf-8", buffering=1)
    session = Session()
    for line in requests:
        req = json.loads(line)
        op = req.get("op")
        if op == "quit":
            break
        try:
            ops = {
                "setup": session.setup,
                "render": session.render,
                "export_triangles": export_triangles,
                "export_polygons": export_polygons,
            }
            result = ops[op](req)
            result["ok"] = True
        except Exception as exc:
            traceback.print_exc()
            result = {"ok": False, "error": "%s: %s" % (type(exc).__name__, exc)}
        responses.write(json.dumps(result) + "\n")
        if not result["ok"]:
            break
    session.close()
    responses.close()


if __name__ == "__main__":
    main()
