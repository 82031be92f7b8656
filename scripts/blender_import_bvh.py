"""Import a BVH into Blender and save it as a .blend file, without a window.

    blender -b --factory-startup --python scripts/blender_import_bvh.py -- IN.bvh OUT.blend

Written for Blender 3.4 (``bpy.ops.import_anim.bvh``) and sparsemocap's BVH
files: lengths in centimetres, Y up. ``--factory-startup`` ignores the
user's preferences and add-ons; the arguments after ``--`` are this script's.
"""

import builtins
import os
import sys

import bpy
import io_anim_bvh.import_bvh

# Blender 3.4's BVH importer opens the file with mode "rU", which Python 3.11
# rejects (ValueError: invalid mode: 'rU'); Debian's and Ubuntu's blender
# packages run on Python 3.11. Drop the "U".
io_anim_bvh.import_bvh.open = lambda file, mode="r", *args, **kwargs: builtins.open(
    file, mode.replace("U", ""), *args, **kwargs
)

bvh, blend = (os.path.abspath(p) for p in sys.argv[sys.argv.index("--") + 1 :])
bpy.ops.import_anim.bvh(
    filepath=bvh,
    global_scale=0.01,  # centimetres to Blender's metres
    axis_forward="-Z",
    axis_up="Y",
    update_scene_fps=True,
    update_scene_duration=True,
)
scene, armature = bpy.context.scene, bpy.context.object
# "Update Scene Duration" only ever lengthens the timeline: fit it to the take.
scene.frame_end = int(armature.animation_data.action.frame_range[1])
print(f"{armature.name}: {len(armature.data.bones)} bones, frames {scene.frame_start}-{scene.frame_end}")
bpy.ops.wm.save_as_mainfile(filepath=blend)
