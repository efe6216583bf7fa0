"""Pose files out: a CloudCompare matrix per scan and one plain CSV of every scan.

* CloudCompare: ``scan_NNNN.txt`` holding the 4x4 ``T_out_scan`` (4 rows of 4 numbers), what CloudCompare's
  "Edit > Apply transformation" and its command line ``-APPLY_TRANS`` read; RiSCAN PRO imports the same
  4x4 ascii matrix as a SOP.
* CSV: one row per scan: ``scan, index, status, x, y, z`` (m, the scan origin in the output frame),
  ``omega, phi, kappa`` (deg: R = Rx(omega) Ry(phi) Rz(kappa), the photogrammetric convention of Cyclone's
  and SCENE's exports), ``sigma_x, sigma_y, sigma_z`` (m), ``sigma_omega, sigma_phi, sigma_kappa`` (deg) and
  the stationing accuracy (``sigma_position_mm``, ``sigma_orientation_mgon``). The sigmas are the adjusted
  covariance (parent-frame perturbation, core/transforms.py) propagated to these parameters through the
  derivative of (omega, phi, kappa) with respect to a small rotation about the output axes; a scan without
  covariance has empty sigma cells. Only placed scans (registered, flagged) have rows.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.transforms import exp_so3

CSV_COLUMNS = [
    "scan",
    "index",
    "status",
    "x",
    "y",
    "z",
    "omega_deg",
    "phi_deg",
    "kappa_deg",
    "sigma_x_m",
    "sigma_y_m",
    "sigma_z_m",
    "sigma_omega_deg",
    "sigma_phi_deg",
    "sigma_kappa_deg",
    "sigma_position_mm",
    "sigma_orientation_mgon",
]


def omega_phi_kappa(R: np.ndarray) -> np.ndarray:
    """(omega, phi, kappa) in radians with R = Rx(omega) Ry(phi) Rz(kappa)."""
    return Rotation.from_matrix(R).as_euler("XYZ")


def opk_sigmas(R: np.ndarray, C_rot: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Sigmas (rad) of omega, phi, kappa from the 3x3 covariance of a parent-frame small rotation
    (R_true = Exp(dphi) R): J = d(opk)/d(dphi) by central differences, C_opk = J C J^T."""
    J = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        a = omega_phi_kappa(exp_so3(d) @ R)
        b = omega_phi_kappa(exp_so3(-d) @ R)
        J[:, k] = (a - b) / (2 * h)
    return np.sqrt(np.maximum(np.diag(J @ C_rot @ J.T), 0.0))


def write_cloudcompare(folder: Path, scan_id: str, T: np.ndarray) -> Path:
    path = Path(folder) / f"{scan_id}.txt"
    path.write_text("\n".join(" ".join(f"{x:.12g}" for x in row) for row in np.asarray(T, float)) + "\n")
    return path


def csv_row(scan: dict, T: np.ndarray, covariance: np.ndarray | None, R_out_project: np.ndarray) -> dict:
    """One CSV row; ``R_out_project`` turns the covariance (project axes) into the output frame's axes."""
    opk = np.degrees(omega_phi_kappa(T[:3, :3]))
    row = {
        "scan": scan["id"],
        "index": scan["index"],
        "status": scan["status"],
        "x": f"{T[0, 3]:.5f}",
        "y": f"{T[1, 3]:.5f}",
        "z": f"{T[2, 3]:.5f}",
        "omega_deg": f"{opk[0]:.7f}",
        "phi_deg": f"{opk[1]:.7f}",
        "kappa_deg": f"{opk[2]:.7f}",
    }
    if covariance is not None:
        C = np.asarray(covariance, float)
        Ct = R_out_project @ C[:3, :3] @ R_out_project.T
        Cr = R_out_project @ C[3:, 3:] @ R_out_project.T
        st = np.sqrt(np.maximum(np.diag(Ct), 0.0))
        sr = np.degrees(opk_sigmas(T[:3, :3], Cr))
        row |= {f"sigma_{k}_m": f"{v:.6f}" for k, v in zip("xyz", st)}
        row |= {f"sigma_{k}_deg": f"{v:.7f}" for k, v in zip(("omega", "phi", "kappa"), sr)}
    acc = scan.get("stationing_accuracy") or {}
    if acc:
        row["sigma_position_mm"] = f"{acc['position_mm']:.3f}"
        row["sigma_orientation_mgon"] = f"{acc['orientation_mgon']:.3f}"
    return row


def write_csv(path: Path, rows: list[dict], comments: list[str]) -> None:
    """The rows under ``# ``-comment lines (frame, CRS, transformation)."""
    with open(path, "w", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, restval="")
        w.writeheader()
        w.writerows(rows)
