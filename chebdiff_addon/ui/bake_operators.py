"""The bake operators (thin: the work is in :mod:`..bake`).

- ``chebdiff.bake``: bake the tables. Interactive: modal, a worker thread computes,
  an event timer polls it and applies the result on the main thread; progress in the
  status bar and the panel; Esc / right-click cancels. Background mode
  (``bpy.app.background``) or EXEC: synchronous.
- ``chebdiff.fit_to_scene``: "Fit Tables to Scene": analyse the scene (:mod:`..bake.scene_analysis`),
  bake on the fitted domain (same modal / synchronous machinery as the bake), then
  pick the smallest L meeting the tolerance.
- ``chebdiff.check_coverage``: fraction of the current frame's directions outside the
  baked domain (stored on the material, shown by the panel).
- ``chebdiff.cancel_bake``: cancel a running bake (panel button).
"""
from __future__ import annotations

import bpy
from bpy.props import StringProperty

from ..bake import bake_results, bake_settings, bake_worker, scene_analysis
from ..shading import table_images
from .operators import redraw_panels, target_material


class _ModalBake:
    """The modal part of a bake (a worker thread, an event timer polling it): shared by
    Bake and Fit Tables to Scene."""

    _timer = None
    _job = None

    def _start_modal(self, context, job):
        self.material = job.material_name
        self._job = job
        bake_worker.ACTIVE_JOBS[job.material_name] = job
        job.start()
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        self._status(context, f"chebdiff: baking {job.material_name} (Esc to cancel)")
        return {'RUNNING_MODAL'}

    @staticmethod
    def _status(context, text):
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(text)

    def modal(self, context, event):
        job = self._job
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS' and not job.is_cancelled():
            job.cancel()
            self._status(context, f"chebdiff: cancelling the bake of {job.material_name}…")
            return {'RUNNING_MODAL'}
        if event.type == 'TIMER':
            if job.finished:
                return self._finish(context)
            context.window_manager.progress_update(int(job.fraction * 100))
            self._status(context, f"chebdiff: baking {job.material_name}: {job.fraction * 100:.0f}% "
                                  f"{job.message} (Esc to cancel)")
            redraw_panels(context)
        return {'PASS_THROUGH'}

    def _finish(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self._status(context, None)
        job = self._job
        level, message = bake_results.finish_job(bake_worker.find_material(job), job)
        self.report({level}, message)
        redraw_panels(context)
        return {'CANCELLED'} if level == 'ERROR' or job.state == 'CANCELLED' else {'FINISHED'}

    def cancel(self, context):  # Blender closes the window / file while the modal runs
        if self._job is not None:
            self._job.cancel()
            self._job.join(5.0)
            bake_worker.ACTIVE_JOBS.pop(self._job.material_name, None)
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            context.window_manager.progress_end()


def _sync_progress(material):
    return bake_worker.stdout_progress(f"bake {material.name}: ", steps=10)


class CHEBDIFF_OT_bake(_ModalBake, bpy.types.Operator):
    """Bake the diffraction lookup tables of the material (Esc or right-click cancels)"""

    bl_idname = "chebdiff.bake"
    bl_label = "Bake Diffraction Tables"
    bl_options = {'REGISTER', 'UNDO'}

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})

    def _material(self, context):
        material = target_material(context, self.material)
        if material is None:
            self.report({'ERROR'}, f"no material {self.material!r}" if self.material
                        else "no material to bake (select an object with a material, or use Add Diffraction Skin)")
        return material

    def execute(self, context):
        material = self._material(context)
        if material is None:
            return {'CANCELLED'}
        if material.name in bake_worker.ACTIVE_JOBS:
            self.report({'ERROR'}, f"a bake of {material.name!r} is already running")
            return {'CANCELLED'}
        level, message = bake_results.bake_material(material, progress=_sync_progress(material), scene=context.scene)
        self.report({level}, message)
        return {'CANCELLED'} if level == 'ERROR' else {'FINISHED'}

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        material = self._material(context)
        if material is None:
            return {'CANCELLED'}
        if material.name in bake_worker.ACTIVE_JOBS:
            self.report({'ERROR'}, f"a bake of {material.name!r} is already running")
            return {'CANCELLED'}
        try:
            job = bake_worker.new_job(material, context.scene)
        except bake_settings.BakeError as exc:
            material.chebdiff.last_error = str(exc)
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        return self._start_modal(context, job)


class CHEBDIFF_OT_fit_to_scene(_ModalBake, bpy.types.Operator):
    """Bake only the angles the scene's cameras, lights and objects produce over the frame range (less memory, \
sharper colours), then use the lowest Quality that meets the error tolerance"""

    bl_idname = "chebdiff.fit_to_scene"
    bl_label = "Fit Tables to Scene"
    bl_options = {'REGISTER', 'UNDO'}

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})

    def _prepare(self, context):
        material = target_material(context, self.material)
        if material is None:
            self.report({'ERROR'}, "no material to fit (select an object wearing a Diffraction Skin)")
            return None, None
        if material.name in bake_worker.ACTIVE_JOBS:
            self.report({'ERROR'}, f"a bake of {material.name!r} is already running")
            return None, None
        s = material.chebdiff
        try:
            with bake_settings.restored_on_error(s, ("method", "max_L", "domain")):
                if s.method != 'CHEBYSHEV':
                    s.method = 'CHEBYSHEV'
                    self.report({'INFO'}, "scene-fitted tables are Chebyshev tables: method set to Chebyshev")
                if s.max_L > bake_settings.MAX_CHEBYSHEV_L:
                    s.max_L = bake_settings.MAX_CHEBYSHEV_L
                s.domain = 'SCENE'
                job = bake_worker.new_job(material, context.scene)
        except bake_settings.BakeError as exc:
            s.last_error = str(exc)
            self.report({'ERROR'}, str(exc))
            return material, None
        job.pick_L = True
        fit = job.settings.scene_fit.meta
        self.report({'INFO'}, f"scene analysed: {fit['samples']} direction pairs over frames "
                              f"{fit['frame_start']}…{fit['frame_end']} (step {fit['frame_step']}), extent "
                              f"{fit['extent']:.2f}, mean w width {fit['mean_w_width']:.2f}")
        return material, job

    def execute(self, context):
        material, job = self._prepare(context)
        if job is None:
            return {'CANCELLED'}
        job.on_progress = _sync_progress(material)
        job.run()
        level, message = bake_results.finish_job(bake_worker.find_material(job), job)
        if level != 'ERROR':
            message += f"; L = {material.chebdiff.L}"
        self.report({level}, message)
        return {'CANCELLED'} if level == 'ERROR' or job.state == 'CANCELLED' else {'FINISHED'}

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        material, job = self._prepare(context)
        if job is None:
            return {'CANCELLED'}
        return self._start_modal(context, job)


class CHEBDIFF_OT_check_coverage(bpy.types.Operator):
    """Check whether the current frame's camera and lights stay inside the directions the tables were baked for"""

    bl_idname = "chebdiff.check_coverage"
    bl_label = "Check Coverage"

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})

    def execute(self, context):
        material = target_material(context, self.material)
        if material is None or table_images.tables_record(material) is None:
            self.report({'ERROR'}, "no baked material to check")
            return {'CANCELLED'}
        fraction = scene_analysis.check_coverage(context.scene, material)
        if fraction > scene_analysis.OUTSIDE_WARN:
            self.report({'WARNING'}, f"{fraction:.1%} of the directions at frame {context.scene.frame_current} "
                                     f"lie outside what {material.name!r} was baked for: Fit Tables to Scene again")
        else:
            self.report({'INFO'}, f"frame {context.scene.frame_current}: {fraction:.1%} of the sampled directions "
                                  f"outside the baked domain of {material.name!r}")
        redraw_panels(context)
        return {'FINISHED'}


class CHEBDIFF_OT_cancel_bake(bpy.types.Operator):
    """Cancel the running bake of this material (the previous tables are kept)"""

    bl_idname = "chebdiff.cancel_bake"
    bl_label = "Cancel Bake"

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})

    def execute(self, context):
        material = target_material(context, self.material)
        job = bake_worker.ACTIVE_JOBS.get(material.name) if material is not None else None
        if job is None:
            self.report({'WARNING'}, "no bake is running")
            return {'CANCELLED'}
        job.cancel()
        return {'FINISHED'}


CLASSES = (
    CHEBDIFF_OT_bake,
    CHEBDIFF_OT_fit_to_scene,
    CHEBDIFF_OT_check_coverage,
    CHEBDIFF_OT_cancel_bake,
)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
