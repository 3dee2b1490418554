"""``coddyac view``: an archive played in a web browser by the JavaScript decoder (``web/``).

The site is a page (``viewer.html``, ``viewer.js``: plain WebGL), the decoder's ES modules with
fzstd (``coddyac-web/``), the archive's directory as it is (``archive/``), and ``info.json``
(what ``inspect`` says of it). :func:`serve` serves it on 127.0.0.1 with the standard library's
HTTP server; :func:`export_site` writes it as a folder any static web server can host.
"""

from coddyac_batch.view.site import export_site, serve, site_files

__all__ = ["export_site", "serve", "site_files"]
