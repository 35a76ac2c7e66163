"""The RGB-only student and its robot runtime. Training side (torch): the network (``model``), its
training (``train``, ``data``), held-out metrics (``evaluate``, ``metrics``), checkpoints and shipped
students (``checkpoint``, ``pretrained/``), reports and plots (``report``, ``plots``). Robot side
(numpy, onnxruntime, OpenCV only; nothing of the simulator): the ONNX filter runtime (``runtime``) and
the robot script (``run``, ``python -m student_edge.run``). It may import the dataset store and the
teacher's mathematics below it, never ``export`` or ``teacher_drake.evaluation`` above it."""
