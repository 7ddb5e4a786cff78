# Import vsim before any test module imports mujoco: vsim chooses the GL back end (EGL).
import vsim  # noqa: F401
