"""``assys run --config``: a broken file is a message naming the key (nothing starts), ``--check``
validates, and a valid file runs the supervisor against the cell it describes (here the virtual
cameras and controller, reached through the URLs and the port in the file)."""

from __future__ import annotations

from pathlib import Path

from assys.cli import main
from assys.sim.scenario import BoxScript, DemoCell

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "cell.example.toml"


def _cell_file(tmp_path, replacements=()):
    from assys.sim import default_rig

    text = EXAMPLE.read_text().replace('password_env = "ASSYS_CAMERA_PASSWORD"', 'password = "pass"')
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "cell.toml"
    path.write_text(text)
    default_rig().save(tmp_path / "rig.yaml")
    return path


def test_broken_config_is_refused_with_the_key_named(tmp_path, capsys):
    path = _cell_file(tmp_path, [('host = "192.168.0.10"', "host = 10")])
    assert main(["run", "--config", str(path)]) == 1
    err = capsys.readouterr().err
    assert "[robot] host: must be a non-empty string" in err and str(path) in err
    assert main(["run", "--config", str(tmp_path / "missing.toml")]) == 1
    assert "cannot be read" in capsys.readouterr().err


def test_check_validates_without_connecting(tmp_path, capsys):
    path = _cell_file(tmp_path)
    assert main(["run", "--config", str(path), "--check"]) == 0
    assert "valid" in capsys.readouterr().out


def test_run_drives_the_cell_described_by_the_file(tmp_path, capsys):
    cell = DemoCell(fps=10.0, script=BoxScript(enter_when_y_mm=1e9)).start()
    try:
        urls = ",\n".join(f'  "{u}"' for u in cell.urls)
        text_urls = EXAMPLE.read_text().split("urls = [")[1].split("]")[0]
        path = _cell_file(
            tmp_path,
            [
                (text_urls, "\n" + urls + ",\n"),
                ('host = "192.168.0.10"', 'host = "127.0.0.1"'),
                ("port = 6000", f"port = {cell.controller.ports['assys']}"),
                ("frame_timeout_s = 0.075", "frame_timeout_s = 0.4"),
                ("max_age_s = 0.2", "max_age_s = 0.4"),
                ("sync_tolerance_s = 0.035", "sync_tolerance_s = 0.06"),
                ('log = "assys-events.jsonl"', 'log = "events.jsonl"'),
            ],
        )
        code = main(["run", "--config", str(path), "--duration", "4"])
    finally:
        cell.stop()
    out = capsys.readouterr().out
    assert code == 0
    assert "STARTING -> MONITORING" in out, out
    assert "FAULT" not in out, out
    assert (tmp_path / "events.jsonl").read_text().count('"to": "MONITORING"') == 1
