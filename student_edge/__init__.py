"""The RGB-only student and its robot runtime. Training side (torch): the network (``model``), its
training (``train``, ``data``), held-out metrics (``evaluate``, ``metrics``), checkpoints and shipped
students (``checkpoint``, ``pretrained/``), reports and plots (``report``, ``plots``). Robot side
(numpy, onnxruntime, OpenCV only; nothing of the simulator): the ONNX filter runtime (``runtime``) and
the robot script (``run``, ``python -m student_edge.run``). It may import ``teacher_drake`` below it
(the dataset store, the teacher's mathematics, the shared root modules), never ``export`` or the application
``dcbf`` above it."""
