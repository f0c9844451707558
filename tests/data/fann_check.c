/* Test helper: load a .net file with the real FANN library and run it, or create and save a
 * 12-3-1 network (tanh hidden, linear output) the way a FANN user would.
 *   fann_check run FILE x1..x12      prints the output
 *   fann_check save FILE x1..x12     saves a random network, prints its output */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "floatfann.h"

int main(int argc, char **argv) {
    struct fann *ann;
    fann_type in[12];
    if (argc != 15) return 2;
    for (int i = 0; i < 12; i++) in[i] = atof(argv[3 + i]);
    if (strcmp(argv[1], "save") == 0) {
        ann = fann_create_standard(3, 12, 3, 1);
        fann_set_activation_function_hidden(ann, FANN_SIGMOID_SYMMETRIC);
        fann_set_activation_function_output(ann, FANN_LINEAR);
        fann_randomize_weights(ann, -1.0, 1.0);
        if (fann_save(ann, argv[2]) != 0) return 1;
    } else {
        ann = fann_create_from_file(argv[2]);
        if (!ann) return 1;
    }
    printf("%.9f\n", fann_run(ann, in)[0]);
    fann_destroy(ann);
    return 0;
}
