"""``mtrr console``: open the operator console of the ``mtrr serve`` running on a data folder."""

from __future__ import annotations

import webbrowser

import click

from mtrr_kg import config
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.errors import InputError


@click.command("console")
@click.option(
    "--data",
    "data",
    default=None,
    envvar="MTRR_DATA",
    help="Data folder of the running `mtrr serve` [MTRR_DATA]; default: ./mtrr-data.",
)
@click.option("--print-url", is_flag=True, help="Only print the console's URL; do not open a browser.")
@handle_errors
def command(data: str | None, print_url: bool) -> None:
    """Open the operator console of a running `mtrr serve` (or `mtrr demo --http`) in the default
    browser; prints its URL, and only prints it when there is no browser to open.

    The URL is the one the server wrote to DATA/http.url when it started.
    """
    from mtrr_kg.web.server import URL_FILE, running_url

    folder = config.data_dir(data)
    url = running_url(folder)
    if url is None:
        raise InputError(
            f"no running mtrr serve on {folder} ({folder / URL_FILE} is missing)",
            hint="start one with `mtrr serve` (HTTP is on by default), or give --data of the one running",
        )
    page = url.rstrip("/") + "/console/"
    click.echo(page)
    if not print_url and not webbrowser.open(page):
        click.echo("no browser to open here: open the URL above in one", err=True)
