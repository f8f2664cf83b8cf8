"""The browser viewer: relight a reconstructed SVBRDF in real time (WebGL2).

``pocketrefl view OUT`` serves ``static/`` (plain JavaScript, no build step) and the SVBRDF's
maps and chart lobes (:mod:`.data`) from a local web server (:mod:`.server`).
"""

from .server import ViewerServer, serve

__all__ = ["ViewerServer", "serve"]
