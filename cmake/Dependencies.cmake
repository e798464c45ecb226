# Every find_package of mgps, in one place. All come from Debian packages (scripts/install-deps.sh).
find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d flann)
find_package(nlohmann_json 3 REQUIRED)
find_package(GTest REQUIRED)
