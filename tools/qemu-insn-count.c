/*
 * A QEMU TCG plugin that counts the guest instructions a program executes and prints the total at exit
 * ("insns N" on QEMU's log: add `-d plugin`, and `-D FILE` to write it to a file).
 *
 * Debian packages QEMU's plugin interface in its binaries (qemu-user's `-plugin`) but ships neither the
 * example plugins nor the header, so this file declares the few calls it makes itself, as QEMU 7.2's
 * qemu-plugin.h documents them (plugin API version 1; Debian bookworm's qemu-user). Newer QEMUs renamed the
 * inline counter (qemu_plugin_register_vcpu_tb_exec_inline_per_vcpu) and raised the minimum API version:
 * there QEMU refuses to load this file by name, it does not miscount.
 *
 * Why it counts exactly: at translation, each translated block gets an inline add of its instruction count,
 * executed every time the block runs (QEMU stops a block early at an exception, so a partial block is rare
 * and counted in full: an over-count of at most a block per exception). One guest thread, one counter.
 *
 *   gcc -shared -fPIC -O2 -o libinsn.so tools/qemu-insn-count.c
 *   qemu-aarch64 -L /usr/aarch64-linux-gnu -plugin ./libinsn.so -d plugin -D count.log PROGRAM ARGS...
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

typedef uint64_t qemu_plugin_id_t;
struct qemu_plugin_tb;
/* enum qemu_plugin_op: the one value used. */
enum { QEMU_PLUGIN_INLINE_ADD_U64 = 0 };

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id,
                                           void (*cb)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb));
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
void qemu_plugin_register_vcpu_tb_exec_inline(struct qemu_plugin_tb *tb, int op, void *ptr, uint64_t imm);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, void (*cb)(qemu_plugin_id_t id, void *userdata),
                                    void *userdata);
void qemu_plugin_outs(const char *string);

/* The API version this plugin was written against; QEMU checks it at load. */
__attribute__((visibility("default"))) int qemu_plugin_version = 1;

static uint64_t executed;

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    (void)id;
    qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &executed,
                                             qemu_plugin_tb_n_insns(tb));
}

static void on_exit(qemu_plugin_id_t id, void *userdata)
{
    char line[48];
    (void)id;
    (void)userdata;
    snprintf(line, sizeof line, "insns %llu\n", (unsigned long long)executed);
    qemu_plugin_outs(line);
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id, const void *info, int argc,
                                                                char **argv)
{
    (void)info;
    (void)argc;
    (void)argv;
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
    qemu_plugin_register_atexit_cb(id, on_exit, NULL);
    return 0;
}
