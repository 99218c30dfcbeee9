"""A small synthetic CT series written with pydicom, with a known patient and study (for the DICOM tests)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, generate_uid

__all__ = ["IDENTITY", "write_ct_series"]

IDENTITY = {
    "PatientName": "Doe^Jane",
    "PatientID": "P-0042",
    "PatientBirthDate": "19700101",
    "PatientSex": "F",
    "StudyInstanceUID": "1.2.826.0.1.3680043.8.498.1",
    "StudyDate": "20240131",
    "StudyTime": "101500",
    "StudyID": "77",
    "AccessionNumber": "ACC9",
    "StudyDescription": "CT head",
    "SeriesInstanceUID": "1.2.826.0.1.3680043.8.498.2",
    "SeriesDescription": "Head 1mm",
    "SeriesNumber": "3",
    "Modality": "CT",
}


def write_ct_series(folder: Path, shape=(20, 18, 10), spacing=(0.8, 0.8, 2.0)) -> None:
    """A small CT series (axial slices, HU through RescaleIntercept) with IDENTITY's patient and study."""
    rows, cols, n = shape
    data = np.full((n, rows, cols), 0, np.uint16)  # stored 0 = -1024 HU
    data[2:8, 4:16, 3:15] = 1024 + 40
    data[3:7, 7:12, 6:11] = 1024 + 1400
    for k in range(n):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        for key, value in IDENTITY.items():
            setattr(ds, key, value)
        ds.SOPClassUID, ds.SOPInstanceUID = meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID
        ds.Rows, ds.Columns = rows, cols
        ds.PixelSpacing = [spacing[1], spacing[0]]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [0.0, 0.0, k * spacing[2]]
        ds.InstanceNumber = k + 1
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.RescaleIntercept, ds.RescaleSlope, ds.RescaleType = -1024, 1, "HU"
        ds.PixelData = data[k].tobytes()
        ds.save_as(folder / f"s{k:03d}.dcm", enforce_file_format=True)
