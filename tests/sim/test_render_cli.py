"""`retinav render` writes the frames people look at."""

from pathlib import Path

import cv2

from server.cli import main


def test_render_frame_and_sheet(tmp_path: Path) -> None:
    out = tmp_path / "f.png"
    assert (
        main(
            [
                "render",
                "--eye-seed",
                "3001",
                "--episode-seed",
                "2",
                "--tip-height-mm",
                "0.5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    img = cv2.imread(str(out))
    assert img.shape == (480, 640, 3) and img.mean() > 30
    sheet = tmp_path / "s.png"
    assert main(["render", "--sheet", "--eye-seed", "3001", "--out", str(sheet)]) == 0
    assert cv2.imread(str(sheet)).shape == (3 * 480, 3 * 640, 3)
