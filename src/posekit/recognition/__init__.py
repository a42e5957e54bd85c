"""3-D object recognition and 6-DoF pose from depth with global descriptors, trained from CAD
models (the industrial-recognition design, chapters 4–5).

Pipeline (one small module per stage)::

    filters.py     voxel grid (centroid/centre), pass-through, radius / statistical outliers
    normals.py     PCA normals (k or radius) oriented to the viewpoint
    plane.py       seeded RANSAC dominant plane
    clustering.py  Euclidean clustering with min/max size
    segment.py     the configured filters in order, plane removal, clusters
    views.py       icosphere viewpoints (12/42/162 vertices, 20/80/320 faces) + splat z-buffer
    train.py       training views of meshes / point models -> ViewDatabase
    vfh.py crh.py esf.py  descriptors (PCL layouts; deviations documented per module)
    database.py    versioned .npz + JSON database (no pickle)
    matching.py    k-NN by L1 / L2 / chi-square (brute force or k-d tree)
    pose.py        centroid + axis + CRH roll hypotheses, verification
    candidates.py  hypotheses of a cluster: the view sweep or the k nearest views (hypotheses.py: batched)
    icp_stages.py  coarse-to-fine ICP of a hypothesis, point-to-plane polish onto the fused model
    recognize.py   the orchestrator (filters -> ... -> ICP -> verification -> best pose per cluster)
    sensor_frame.py  the sensor frame of a scene (--sensor-pose, PCD VIEWPOINT, optical axis -z / +z)
    bop_metrics.py   BOP MSSD / MSPD with object symmetries and their average recall
    scene_gen.py   synthetic table scenes with ground truth and structured-light noise

Example::

    from posekit.recognition import train_database, recognize, ModelSource, TrainingConfig
    db = train_database([ModelSource("milk", read_pcd("milk.pcd"))], TrainingConfig(level=1))
    result = recognize(scene.xyz, db)          # result.detections[i].T_camera_object
"""

from posekit.recognition.database import ViewDatabase, load_database, save_database
from posekit.recognition.pipeline_config import RecognitionConfig, TrainingConfig
from posekit.recognition.recognize import Detection, RecognitionResult, recognize
from posekit.recognition.train import ModelSource, train_database

__all__ = ["Detection", "ModelSource", "RecognitionConfig", "RecognitionResult", "TrainingConfig",
           "ViewDatabase", "load_database", "recognize", "save_database", "train_database"]
