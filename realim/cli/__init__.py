"""The `realim` command: a thin click shell over library functions.

Each subcommand lives in a module of its own here and registers itself on `cli`. Any `RealimError`, and any
`OSError` (disk full, permission denied, a path that is not a folder) or `MemoryError`, becomes one line on stderr
and exit status 2; click's own usage errors also exit 2. Writers build their outputs aside and rename them into
place, so an error leaves nothing half-written.
"""

import errno
import importlib
import pkgutil
import sys
from typing import Any

import click

from realim import __version__
from realim.errors import RealimError

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}
# import name -> the extra that installs it (pyproject.toml); `pip install realim` alone has none of them
EXTRA_OF_MODULE = {
    **dict.fromkeys(("rosbags", "mcap", "mcap_ros1", "mcap_ros2", "cv2", "lz4", "open3d"), "convert"),
    **dict.fromkeys(("trimesh", "rtree"), "sim"),
    **dict.fromkeys(("viser", "matplotlib"), "view"),
    "torch": "models",
    **dict.fromkeys(("fastapi", "uvicorn", "sqlalchemy", "alembic", "jinja2", "httpx", "psycopg"), "server"),
    **dict.fromkeys(("dask", "distributed"), "cluster"),
}


def describe_os_error(err: OSError) -> str:
    """One line for an operating-system error: the path(s), what the system said, the errno's name.

    >>> describe_os_error(OSError(errno.ENOSPC, "No space left on device", "/data/out.npz"))
    '/data/out.npz: No space left on device (ENOSPC); nothing was written there'
    """
    where = ": ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
    what = err.strerror or str(err) or type(err).__name__
    code = f" ({errno.errorcode[err.errno]})" if err.errno is not None and err.errno in errno.errorcode else ""
    return f"{where + ': ' if where else ''}{what}{code}; nothing was written there"


class RealimGroup(click.Group):
    """A click group that reports errors as one line and exit status 2, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        """Run the subcommand, translating realim's, the system's and memory errors."""
        try:
            return super().invoke(ctx)
        except RealimError as err:
            click.echo(f"realim: error: {err}", err=True)
            ctx.exit(2)
        except ModuleNotFoundError as err:
            extra = EXTRA_OF_MODULE.get((err.name or "").partition(".")[0])
            if extra is None:
                raise
            msg = f"this command needs the '{extra}' extra ({err}); install it with: pip install 'realim[{extra}]'"
            click.echo(f"realim: error: {msg}", err=True)
            ctx.exit(2)
        except OSError as err:
            click.echo(f"realim: error: {describe_os_error(err)}", err=True)
            ctx.exit(2)
        except MemoryError:
            msg = "out of memory; free memory or give the command a smaller input (fewer sequences, --jobs 1)"
            click.echo(f"realim: error: {msg}", err=True)
            ctx.exit(2)
        except KeyboardInterrupt:
            click.echo("realim: interrupted; nothing half-written was left behind", err=True)
            ctx.exit(130)


@click.group(cls=RealimGroup, context_settings=CONTEXT)
@click.version_option(__version__, "-V", "--version", prog_name="realim")
def cli() -> None:
    """realim: the Real-IM dataset toolkit, simulator (Sim-IM) and benchmark.

    \b
    Start with:  realim demo            (simulate, convert, forecast, score; then view)
                 realim synth --help    (make simulated data)
    """


def _register() -> None:
    """Add the COMMANDS of every module in this package (data_commands, synth_command, ...) to `cli`.

    Command modules import their heavy libraries inside the command bodies, so start-up stays fast.
    """
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{__name__}.{info.name}")
        for command in getattr(module, "COMMANDS", ()):
            cli.add_command(command)


_register()


def main() -> None:
    """Console entry point."""
    sys.exit(cli.main(prog_name="realim"))
