// SPDX-License-Identifier: MIT
// facecap_pcl example: an offline clean, as capture software would embed it.
//   offline_clean IN.c3d OUT.c3d
// Reads a take, labels its unlabeled fragments, fills the gaps, removes the
// noise, writes the result (atomically) and prints what each stage did.
#include <facecap_pcl/facecap_pcl.h>

#include <cstdio>
#include <exception>

int main(int argc, char** argv) {
    if (argc != 3) {
        std::fprintf(stderr, "usage: %s IN OUT\n", argv[0]);
        return 2;
    }
    try {
        const facecap_pcl::Take take = facecap_pcl::io::read(argv[1]);
        facecap_pcl::CleanOptions options;
        const facecap_pcl::CleanResult r =
                facecap_pcl::clean(take, nullptr, options, [](const std::string& stage, double f) {
                    if (f >= 1.0) std::printf("  %s done\n", stage.c_str());
                });
        facecap_pcl::io::write(r.take, argv[2]);
        std::printf("%s: %zu frames x %zu markers; %zu fragments joined; missing samples %zu -> %zu\n", argv[1],
                    r.report.frames, r.report.markers, r.report.label.assignments.size(), r.report.missing_before,
                    r.report.missing_after);
        return 0;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "offline_clean: %s\n", e.what());
        return 1;
    }
}
