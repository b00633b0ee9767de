/* The V4L2 ABI as the C compiler sees it: sizeof, _Alignof and offsetof of every structure
 * device/v4l2/abi.py defines, the VIDIOC_* request numbers it uses and the constants it
 * copies, one per line:
 *
 *     size STRUCT BYTES ALIGN
 *     offset STRUCT FIELD BYTES
 *     ioctl NAME NUMBER
 *     const NAME NUMBER
 *
 * tests/test_v4l2_abi.py compiles it with gcc against <linux/videodev2.h> (Debian's
 * linux-libc-dev) and runs it natively, and compares every line with the Python definitions.
 * For another architecture (aarch64-linux-gnu-gcc, arm-linux-gnueabihf-gcc) it is compiled
 * with -S -DPROBE_ASM instead: every line becomes an `.ascii "probe ..."` directive in the
 * assembly, with the numbers as the compiler's immediate operands (the kernel's asm-offsets
 * trick), so nothing has to run on the target. GNU C11 (struct timespec), no project headers.
 */
#include <stddef.h>
#include <stdio.h>
#include <sys/time.h>
#include <linux/videodev2.h>

#ifdef PROBE_ASM
/* an immediate prints as 16, $16 (x86) or #16 (arm); 32-bit targets print 0xc0445611 as a
 * negative number: the reader strips the prefix and takes the values modulo 2^32 */
#define EMIT(line, v) __asm__ volatile(".ascii \"probe " line " %0\\n\"" : : "i"(v))
#define SIZE(s) do { EMIT("size " #s, sizeof(struct s)); \
                     EMIT("align " #s, _Alignof(struct s)); } while (0)
#define OFF(s, f) EMIT("offset " #s " " #f, offsetof(struct s, f))
#define IOCTL(n) EMIT("ioctl " #n, (unsigned long)(n))
#define CONST(n) EMIT("const " #n, (unsigned long)(n))
#else
#define SIZE(s) printf("size %s %zu %zu\n", #s, sizeof(struct s), _Alignof(struct s))
#define OFF(s, f) printf("offset %s %s %zu\n", #s, #f, offsetof(struct s, f))
#define IOCTL(n) printf("ioctl %s %lu\n", #n, (unsigned long)(n))
#define CONST(n) printf("const %s %lu\n", #n, (unsigned long)(n))
#endif

int main(void)
{
    SIZE(timeval);
    OFF(timeval, tv_sec); OFF(timeval, tv_usec);

    SIZE(v4l2_capability);
    OFF(v4l2_capability, driver); OFF(v4l2_capability, card); OFF(v4l2_capability, bus_info);
    OFF(v4l2_capability, version); OFF(v4l2_capability, capabilities);
    OFF(v4l2_capability, device_caps); OFF(v4l2_capability, reserved);

    SIZE(v4l2_fmtdesc);
    OFF(v4l2_fmtdesc, index); OFF(v4l2_fmtdesc, type); OFF(v4l2_fmtdesc, flags);
    OFF(v4l2_fmtdesc, description); OFF(v4l2_fmtdesc, pixelformat);
    OFF(v4l2_fmtdesc, mbus_code); OFF(v4l2_fmtdesc, reserved);

    SIZE(v4l2_frmsize_discrete);
    OFF(v4l2_frmsize_discrete, width); OFF(v4l2_frmsize_discrete, height);

    SIZE(v4l2_frmsize_stepwise);
    OFF(v4l2_frmsize_stepwise, min_width); OFF(v4l2_frmsize_stepwise, max_width);
    OFF(v4l2_frmsize_stepwise, step_width); OFF(v4l2_frmsize_stepwise, min_height);
    OFF(v4l2_frmsize_stepwise, max_height); OFF(v4l2_frmsize_stepwise, step_height);

    SIZE(v4l2_frmsizeenum);
    OFF(v4l2_frmsizeenum, index); OFF(v4l2_frmsizeenum, pixel_format);
    OFF(v4l2_frmsizeenum, type); OFF(v4l2_frmsizeenum, discrete);
    OFF(v4l2_frmsizeenum, stepwise); OFF(v4l2_frmsizeenum, reserved);

    SIZE(v4l2_fract);
    OFF(v4l2_fract, numerator); OFF(v4l2_fract, denominator);

    SIZE(v4l2_frmival_stepwise);
    OFF(v4l2_frmival_stepwise, min); OFF(v4l2_frmival_stepwise, max);
    OFF(v4l2_frmival_stepwise, step);

    SIZE(v4l2_frmivalenum);
    OFF(v4l2_frmivalenum, index); OFF(v4l2_frmivalenum, pixel_format);
    OFF(v4l2_frmivalenum, width); OFF(v4l2_frmivalenum, height); OFF(v4l2_frmivalenum, type);
    OFF(v4l2_frmivalenum, discrete); OFF(v4l2_frmivalenum, stepwise);
    OFF(v4l2_frmivalenum, reserved);

    SIZE(v4l2_pix_format);
    OFF(v4l2_pix_format, width); OFF(v4l2_pix_format, height);
    OFF(v4l2_pix_format, pixelformat); OFF(v4l2_pix_format, field);
    OFF(v4l2_pix_format, bytesperline); OFF(v4l2_pix_format, sizeimage);
    OFF(v4l2_pix_format, colorspace); OFF(v4l2_pix_format, priv); OFF(v4l2_pix_format, flags);
    OFF(v4l2_pix_format, ycbcr_enc); OFF(v4l2_pix_format, quantization);
    OFF(v4l2_pix_format, xfer_func);

    SIZE(v4l2_rect);
    OFF(v4l2_rect, left); OFF(v4l2_rect, top); OFF(v4l2_rect, width); OFF(v4l2_rect, height);

    SIZE(v4l2_clip);
    OFF(v4l2_clip, c); OFF(v4l2_clip, next);

    SIZE(v4l2_window);
    OFF(v4l2_window, w); OFF(v4l2_window, field); OFF(v4l2_window, chromakey);
    OFF(v4l2_window, clips); OFF(v4l2_window, clipcount); OFF(v4l2_window, bitmap);
    OFF(v4l2_window, global_alpha);

    SIZE(v4l2_format);
    OFF(v4l2_format, type); OFF(v4l2_format, fmt);
    OFF(v4l2_format, fmt.pix); OFF(v4l2_format, fmt.win); OFF(v4l2_format, fmt.raw_data);

    SIZE(v4l2_captureparm);
    OFF(v4l2_captureparm, capability); OFF(v4l2_captureparm, capturemode);
    OFF(v4l2_captureparm, timeperframe); OFF(v4l2_captureparm, extendedmode);
    OFF(v4l2_captureparm, readbuffers); OFF(v4l2_captureparm, reserved);

    SIZE(v4l2_outputparm);
    OFF(v4l2_outputparm, capability); OFF(v4l2_outputparm, outputmode);
    OFF(v4l2_outputparm, timeperframe); OFF(v4l2_outputparm, extendedmode);
    OFF(v4l2_outputparm, writebuffers); OFF(v4l2_outputparm, reserved);

    SIZE(v4l2_streamparm);
    OFF(v4l2_streamparm, type); OFF(v4l2_streamparm, parm);
    OFF(v4l2_streamparm, parm.capture); OFF(v4l2_streamparm, parm.output);
    OFF(v4l2_streamparm, parm.raw_data);

    SIZE(v4l2_requestbuffers);
    OFF(v4l2_requestbuffers, count); OFF(v4l2_requestbuffers, type);
    OFF(v4l2_requestbuffers, memory); OFF(v4l2_requestbuffers, capabilities);
    OFF(v4l2_requestbuffers, flags); OFF(v4l2_requestbuffers, reserved);

    SIZE(v4l2_timecode);
    OFF(v4l2_timecode, type); OFF(v4l2_timecode, flags); OFF(v4l2_timecode, frames);
    OFF(v4l2_timecode, seconds); OFF(v4l2_timecode, minutes); OFF(v4l2_timecode, hours);
    OFF(v4l2_timecode, userbits);

    SIZE(v4l2_plane);
    OFF(v4l2_plane, bytesused); OFF(v4l2_plane, length); OFF(v4l2_plane, m);
    OFF(v4l2_plane, m.mem_offset); OFF(v4l2_plane, m.userptr); OFF(v4l2_plane, m.fd);
    OFF(v4l2_plane, data_offset); OFF(v4l2_plane, reserved);

    SIZE(v4l2_buffer);
    OFF(v4l2_buffer, index); OFF(v4l2_buffer, type); OFF(v4l2_buffer, bytesused);
    OFF(v4l2_buffer, flags); OFF(v4l2_buffer, field); OFF(v4l2_buffer, timestamp);
    OFF(v4l2_buffer, timecode); OFF(v4l2_buffer, sequence); OFF(v4l2_buffer, memory);
    OFF(v4l2_buffer, m); OFF(v4l2_buffer, m.offset); OFF(v4l2_buffer, m.userptr);
    OFF(v4l2_buffer, m.planes); OFF(v4l2_buffer, m.fd); OFF(v4l2_buffer, length);
    OFF(v4l2_buffer, reserved2); OFF(v4l2_buffer, request_fd); OFF(v4l2_buffer, reserved);

    SIZE(v4l2_queryctrl);
    OFF(v4l2_queryctrl, id); OFF(v4l2_queryctrl, type); OFF(v4l2_queryctrl, name);
    OFF(v4l2_queryctrl, minimum); OFF(v4l2_queryctrl, maximum); OFF(v4l2_queryctrl, step);
    OFF(v4l2_queryctrl, default_value); OFF(v4l2_queryctrl, flags);
    OFF(v4l2_queryctrl, reserved);

    SIZE(v4l2_querymenu);
    OFF(v4l2_querymenu, id); OFF(v4l2_querymenu, index); OFF(v4l2_querymenu, name);
    OFF(v4l2_querymenu, value); OFF(v4l2_querymenu, reserved);

    SIZE(v4l2_control);
    OFF(v4l2_control, id); OFF(v4l2_control, value);

    IOCTL(VIDIOC_QUERYCAP); IOCTL(VIDIOC_ENUM_FMT); IOCTL(VIDIOC_G_FMT); IOCTL(VIDIOC_S_FMT);
    IOCTL(VIDIOC_REQBUFS); IOCTL(VIDIOC_QUERYBUF); IOCTL(VIDIOC_QBUF); IOCTL(VIDIOC_DQBUF);
    IOCTL(VIDIOC_STREAMON); IOCTL(VIDIOC_STREAMOFF); IOCTL(VIDIOC_G_PARM);
    IOCTL(VIDIOC_S_PARM); IOCTL(VIDIOC_G_CTRL); IOCTL(VIDIOC_S_CTRL); IOCTL(VIDIOC_QUERYCTRL);
    IOCTL(VIDIOC_QUERYMENU); IOCTL(VIDIOC_G_INPUT); IOCTL(VIDIOC_S_INPUT);
    IOCTL(VIDIOC_TRY_FMT); IOCTL(VIDIOC_ENUM_FRAMESIZES); IOCTL(VIDIOC_ENUM_FRAMEINTERVALS);

    CONST(V4L2_BUF_TYPE_VIDEO_CAPTURE); CONST(V4L2_BUF_TYPE_VIDEO_OUTPUT);
    CONST(V4L2_MEMORY_MMAP); CONST(V4L2_FIELD_ANY); CONST(V4L2_FIELD_NONE);
    CONST(V4L2_CAP_VIDEO_CAPTURE); CONST(V4L2_CAP_VIDEO_OUTPUT);
    CONST(V4L2_CAP_VIDEO_CAPTURE_MPLANE); CONST(V4L2_CAP_VIDEO_OUTPUT_MPLANE);
    CONST(V4L2_CAP_VIDEO_M2M_MPLANE); CONST(V4L2_CAP_VIDEO_M2M); CONST(V4L2_CAP_META_CAPTURE);
    CONST(V4L2_CAP_READWRITE); CONST(V4L2_CAP_STREAMING); CONST(V4L2_CAP_DEVICE_CAPS);
    CONST(V4L2_CAP_TIMEPERFRAME);
    CONST(V4L2_FMT_FLAG_COMPRESSED); CONST(V4L2_FMT_FLAG_EMULATED);
    CONST(V4L2_FRMSIZE_TYPE_DISCRETE); CONST(V4L2_FRMSIZE_TYPE_CONTINUOUS);
    CONST(V4L2_FRMSIZE_TYPE_STEPWISE); CONST(V4L2_FRMIVAL_TYPE_DISCRETE);
    CONST(V4L2_FRMIVAL_TYPE_CONTINUOUS); CONST(V4L2_FRMIVAL_TYPE_STEPWISE);
    CONST(V4L2_BUF_FLAG_MAPPED); CONST(V4L2_BUF_FLAG_QUEUED); CONST(V4L2_BUF_FLAG_DONE);
    CONST(V4L2_BUF_FLAG_ERROR); CONST(V4L2_BUF_FLAG_TIMESTAMP_MASK);
    CONST(V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN); CONST(V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC);
    CONST(V4L2_BUF_FLAG_TIMESTAMP_COPY);
    CONST(V4L2_CTRL_TYPE_INTEGER); CONST(V4L2_CTRL_TYPE_BOOLEAN); CONST(V4L2_CTRL_TYPE_MENU);
    CONST(V4L2_CTRL_TYPE_BUTTON); CONST(V4L2_CTRL_TYPE_INTEGER64);
    CONST(V4L2_CTRL_TYPE_CTRL_CLASS); CONST(V4L2_CTRL_TYPE_STRING);
    CONST(V4L2_CTRL_TYPE_BITMASK); CONST(V4L2_CTRL_TYPE_INTEGER_MENU);
    CONST(V4L2_CTRL_FLAG_DISABLED); CONST(V4L2_CTRL_FLAG_GRABBED);
    CONST(V4L2_CTRL_FLAG_READ_ONLY); CONST(V4L2_CTRL_FLAG_INACTIVE);
    CONST(V4L2_CTRL_FLAG_WRITE_ONLY); CONST(V4L2_CTRL_FLAG_NEXT_CTRL);
    CONST(V4L2_CID_BASE); CONST(V4L2_CID_BRIGHTNESS); CONST(V4L2_CID_CONTRAST);
    CONST(V4L2_CID_SATURATION); CONST(V4L2_CID_HUE); CONST(V4L2_CID_AUTO_WHITE_BALANCE);
    CONST(V4L2_CID_EXPOSURE); CONST(V4L2_CID_AUTOGAIN); CONST(V4L2_CID_GAIN);
    CONST(V4L2_CID_POWER_LINE_FREQUENCY); CONST(V4L2_CID_CAMERA_CLASS_BASE);
    CONST(V4L2_CID_EXPOSURE_AUTO); CONST(V4L2_CID_EXPOSURE_ABSOLUTE);
    CONST(V4L2_CID_FOCUS_ABSOLUTE); CONST(V4L2_CID_FOCUS_AUTO);

    CONST(V4L2_PIX_FMT_GREY); CONST(V4L2_PIX_FMT_Y16); CONST(V4L2_PIX_FMT_YUYV);
    CONST(V4L2_PIX_FMT_YVYU); CONST(V4L2_PIX_FMT_UYVY); CONST(V4L2_PIX_FMT_VYUY);
    CONST(V4L2_PIX_FMT_NV12); CONST(V4L2_PIX_FMT_NV21); CONST(V4L2_PIX_FMT_NV16);
    CONST(V4L2_PIX_FMT_NV61); CONST(V4L2_PIX_FMT_YUV420); CONST(V4L2_PIX_FMT_YVU420);
    CONST(V4L2_PIX_FMT_YUV422P); CONST(V4L2_PIX_FMT_RGB24); CONST(V4L2_PIX_FMT_BGR24);
    CONST(V4L2_PIX_FMT_MJPEG); CONST(V4L2_PIX_FMT_JPEG);
    return 0;
}
