import subprocess
import sys

# the modules of realim.models that stay numpy-only: what the protocol, the CLI and the baselines import
NUMPY_MODELS = ("realim.models", "realim.models.baselines", "realim.models.config", "realim.models.evaluation")


def test_importing_everything_but_the_torch_models_leaves_torch_unloaded() -> None:
    """No module outside the torch models pulls torch in, directly or through another module's imports.

    (test_baselines.py checks the source for torch imports; this checks what importing actually loads.)
    """
    code = (
        "import importlib, pkgutil, sys, realim\n"
        f"keep = {NUMPY_MODELS!r}\n"
        "names = [m.name for m in pkgutil.walk_packages(realim.__path__, 'realim.')]\n"
        "names = [n for n in names if not n.endswith('__main__')]\n"
        "names = [n for n in names if not n.startswith('realim.models.') or n in keep]\n"
        "for n in names:\n"
        "    importlib.import_module(n)\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
        "print(len(names))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) > 40  # the CLI, protocol, sim, viewer... were all imported
