"""The Blender side of synthgen: the only code that imports ``bpy``.

It runs as its own process, either ``python worker.py ...`` with the bpy wheel or
``blender -b --python-exit-code 1 -P worker.py -- ...`` with a standalone Blender (5.0 or
Debian's 3.4), so it needs nothing but what Blender bundles: bpy, mathutils and the standard
library. It receives plain numbers (no synthgen objects) as JSON lines on one pipe and answers
on another; Blender's own output stays on stdout/stderr, which the host sends to a log file.

Requests: {"op": "setup", ...scene...}, then {"op": "render", "matrix_world", "sun", "path"},
then {"op": "quit"}. Every request gets one answer: {"ok": true, ...} or {"ok": false, "error"}.
"""

import json
import math
import os
import sys
import traceback
import warnings

import bpy
import mathutils

V5 = bpy.app.version >= (4, 2, 0)


def _reset_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def _import_mesh(path, world_from_file):
    before = set(bpy.data.objects)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
    elif ext == ".ply":
        if hasattr(bpy.ops.wm, "ply_import"):
            bpy.ops.wm.ply_import(filepath=path, forward_axis="Y", up_axis="Z")
        else:
            bpy.ops.import_mesh.ply(filepath=path)
    else:
        raise ValueError("unsupported mesh format: " + ext)
    objects = [o for o in bpy.data.objects if o not in before and o.type == "MESH"]
    if not objects:
        raise ValueError("no mesh objects imported from " + path)
    M = mathutils.Matrix(world_from_file)
    for obj in objects:
        obj.matrix_world = M @ obj.matrix_world
    return objects


def _texture_source(material):
    """The node that gave the material its colour (an image texture), or None."""
    if not material.use_nodes:
        return None
    for node in material.node_tree.nodes:
        if node.type == "TEX_IMAGE" and node.image is not None:
            return node
    return None


def _make_baked(material, has_vertex_colors):
    """Texture as emission: the rendered pixel is the texture's (already lit) colour."""
    material.use_nodes = True
    nt = material.node_tree
    tex = _texture_source(material)
    base = None
    for node in nt.nodes:
        if node.type == "BSDF_PRINCIPLED":
            base = tuple(node.inputs["Base Color"].default_value)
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
    elif has_vertex_colors:
        attr = nt.nodes.new("ShaderNodeVertexColor")
        nt.links.new(attr.outputs["Color"], emit.inputs["Color"])
    elif base is not None:
        emit.inputs["Color"].default_value = base
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])


def _make_lit(material, has_vertex_colors):
    """Keep the importer's Principled BSDF; feed vertex colours in where there is no texture."""
    material.use_nodes = True
    nt = material.node_tree
    if _texture_source(material) is None and has_vertex_colors:
        for node in nt.nodes:
            if node.type == "BSDF_PRINCIPLED":
                attr = nt.nodes.new("ShaderNodeVertexColor")
                nt.links.new(attr.outputs["Color"], node.inputs["Base Color"])


def _setup_materials(objects, shading):
    make = _make_baked if shading == "baked" else _make_lit
    done = set()
    for obj in objects:
        mesh = obj.data
        has_vc = bool(getattr(mesh, "color_attributes", None) and len(mesh.color_attributes))
        if not mesh.materials:
            mesh.materials.append(bpy.data.materials.new("synthgen_default"))
        for mat in mesh.materials:
            if mat is not None and mat.name not in done:
                make(mat, has_vc)
                done.add(mat.name)


def _setup_device(scene, device):
    """Pick Cycles' device; 'auto' takes a GPU when one exists. Returns the device used."""
    scene.cycles.device = "CPU"
    if device == "cpu":
        return "CPU"
    prefs = bpy.context.preferences.addons["cycles"].preferences
    for backend in ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL"):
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
    if device == "gpu":
        raise RuntimeError("--device gpu: Cycles finds no GPU (OptiX, CUDA, HIP, oneAPI or Metal)")
    return "CPU"


def _setup_render(scene, req):
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.samples = req["samples"]
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.seed = req["seed"]
    cy.use_animated_seed = False
    # A pixel's samples all go through its centre, so depth is exact at the OpenCV pixel centre
    # and RGB is the surface seen there, with no blur across depth edges.
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 0.01
    if req["shading"] == "baked":
        cy.max_bounces = 0
    r = scene.render
    r.resolution_x, r.resolution_y = req["width"], req["height"]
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


def _setup_world(scene, shading):
    world = bpy.data.worlds.new("synthgen_world")
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = (0.6, 0.7, 0.85, 1.0)
    bg.inputs["Strength"].default_value = 0.0 if shading == "baked" else 0.3
    scene.world = world


def _setup_camera(scene, req):
    cam_data = bpy.data.cameras.new("synthgen_camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = req["sensor_width_mm"]
    cam_data.lens = req["lens_mm"]
    cam_data.shift_x, cam_data.shift_y = req["shift_x"], req["shift_y"]
    cam_data.clip_start = 0.01
    cam_data.clip_end = 1e6
    cam = bpy.data.objects.new("synthgen_camera", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def _setup_sun(scene):
    data = bpy.data.lights.new("synthgen_sun", type="SUN")
    data.energy = 3.0
    data.angle = math.radians(0.5)
    sun = bpy.data.objects.new("synthgen_sun", data)
    scene.collection.objects.link(sun)
    return sun


class Session:
    def __init__(self):
        self.scene = None
        self.camera = None
        self.sun = None

    def setup(self, req):
        scene = _reset_scene()
        objects = _import_mesh(req["mesh"], req["world_from_file"])
        _setup_materials(objects, req["shading"])
        _setup_render(scene, req)
        _setup_world(scene, req["shading"])
        self.camera = _setup_camera(scene, req)
        self.sun = _setup_sun(scene) if req["shading"] == "lit" else None
        self.scene = scene
        used = _setup_device(scene, req["device"])
        return {"blender": bpy.app.version_string, "device": used,
                "triangles": sum(len(o.data.polygons) for o in objects)}

    def render(self, req):
        self.camera.matrix_world = mathutils.Matrix(req["matrix_world"])
        if self.sun is not None:
            to_sun = mathutils.Vector(req["sun"])
            self.sun.rotation_euler = to_sun.to_track_quat("Z", "Y").to_euler()
        self.scene.render.filepath = req["path"]
        bpy.ops.render.render(write_still=True)
        if not os.path.exists(req["path"]):
            raise RuntimeError("Blender wrote no image to " + req["path"])
        return {"path": req["path"]}


def _args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    return int(argv[0]), int(argv[1])


def main():
    warnings.simplefilter("ignore", DeprecationWarning)  # 5.0 deprecates use_nodes; 3.4 needs it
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
            result = session.setup(req) if op == "setup" else session.render(req)
            result["ok"] = True
        except Exception as exc:
            traceback.print_exc()
            result = {"ok": False, "error": "%s: %s" % (type(exc).__name__, exc)}
        responses.write(json.dumps(result) + "\n")
        if not result["ok"]:
            break
    responses.close()


if __name__ == "__main__":
    main()
