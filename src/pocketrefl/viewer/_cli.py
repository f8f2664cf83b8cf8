"""``pocketrefl view``: serve the WebGL viewer of an SVBRDF folder on this machine."""

from __future__ import annotations

from pathlib import Path

import click

from .._shared.cli import friendly
from .._shared.progress import console


@click.command("view")
@click.argument("svbrdf", type=click.Path(path_type=Path))
@click.option("--port", type=int, default=8765, show_default=True, help="0: any free port.")
@click.option("--no-browser", is_flag=True, help="Do not open a browser; print the address.")
@friendly
def view(svbrdf: Path, port: int, no_browser: bool) -> None:
    """Relight the SVBRDF in the browser: drag to move the light (Ctrl-C stops)."""
    from .server import serve

    server = serve(svbrdf, port=port)
    console.print(f"viewer at [bold]{server.url}[/] (Ctrl-C stops)")
    if not no_browser:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        console.print("stopped")
    finally:
        server.server_close()
