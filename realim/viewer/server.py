"""Starting and stopping the viser server quietly, and the address it is reachable at."""

import contextlib
import io

import viser

__all__ = ["server_url", "start_server", "stop_server"]


def start_server(host: str, port: int) -> viser.ViserServer:
    """A viser server on `host`; a busy `port` makes viser try the next ones (read the bound one from the URL).

    viser prints a banner of its own even when asked not to; realim prints one line instead, so the banner
    is swallowed. One port serves both the page and its websocket.
    """
    with contextlib.redirect_stdout(io.StringIO()):
        return viser.ViserServer(host=host, port=port, verbose=False)


def stop_server(server: viser.ViserServer) -> None:
    """Stop serving and free the port (waits for viser's thread to wind down)."""
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def server_url(server: viser.ViserServer) -> str:
    """The page's address, with the port actually bound."""
    host = server.get_host()
    shown = "localhost" if host in ("0.0.0.0", "::") else host
    return f"http://{shown}:{server.get_port()}/"
