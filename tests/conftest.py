import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "examples" / "contact_cube" / "input_data.json"


def write_input(folder: Path, edit=None, name: str = "input_data.json") -> Path:
    """Copy the tutorial's input into ``folder`` with ``edit(dict)`` applied; returns its path."""
    data = json.loads(TUTORIAL.read_text())
    if edit is not None:
        edit(data)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(json.dumps(data, indent=2))
    return path


@pytest.fixture(scope="session")
def tutorial_run(tmp_path_factory):
    """The tutorial's input exactly as it stands, run once for the whole session."""
    import mpmx

    folder = tmp_path_factory.mktemp("tutorial")
    shutil.copy(TUTORIAL, folder / "input_data.json")
    return mpmx.run(folder / "input_data.json", quiet=True)
